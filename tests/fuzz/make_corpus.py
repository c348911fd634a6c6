#!/usr/bin/env python3
"""Regenerates the seed corpora in tests/fuzz/corpus/ from the project's own examples:
proto/examples (valid and invalid specs), the species presets (proto/species.json) and
the L-systems of docs/spec.md and tests/lsystem. Run from anywhere; it rewrites
corpus/<target>/ (small files, a few dozen per target)."""
import json, os, re, shutil

here = os.path.dirname(os.path.abspath(__file__))
root = os.path.dirname(os.path.dirname(here))
ex = os.path.join(root, "proto", "examples")
species = json.load(open(os.path.join(root, "proto", "species.json")))["species"]

def reset(t):
    d = os.path.join(here, "corpus", t)
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    return d

def write(d, name, text):
    with open(os.path.join(d, name), "w") as f:
        f.write(text)

# spec: every example and invalid example, plus one small request per species.
d = reset("spec")
for sub in ("", "invalid"):
    for f in sorted(os.listdir(os.path.join(ex, sub))):
        if f.endswith(".json") and f != "expected.json":
            write(d, (sub + "-" if sub else "") + f, open(os.path.join(ex, sub, f)).read())
for s in species:
    write(d, "species-" + s["name"] + ".json",
          json.dumps({"species": s["name"], "seed": 3, "lsystem": {"iterations": 4}, "mesh": {"voxel_size": 0.05}}))
    # the preset's L-system spelled out in full, few iterations
    ls = dict(s["lsystem"]); ls["iterations"] = 3
    write(d, "lsystem-" + s["name"] + ".json", json.dumps({"lsystem": ls, "model": s["model"], "mesh": {"voxel_size": 0.05}}))

# skeleton: the valid skeleton-form examples and two small L-system trees.
d = reset("skeleton")
for f in sorted(os.listdir(ex)):
    if f.endswith(".json"):
        doc = json.load(open(os.path.join(ex, f)))
        if "skeleton" in doc or "lsystem" in doc:
            write(d, f, open(os.path.join(ex, f)).read())
for s in species[:2]:
    ls = dict(s["lsystem"]); ls["iterations"] = 2
    write(d, "lsystem-" + s["name"] + ".json", json.dumps({"lsystem": ls, "mesh": {"voxel_size": 0.05}}))

# lsystem: the species presets and textbook systems in fuzz_lsystem's line format.
d = reset("lsystem")
def lsys(name, axiom, prods, iterations=3, defines=None, ignore=None, seed=None):
    lines = ["#iterations %d" % iterations]
    if seed is not None: lines.append("#seed %d" % seed)
    for k, v in (defines or {}).items(): lines.append("#define %s %r" % (k, v))
    if ignore: lines.append("#ignore " + ignore)
    lines.append(axiom)
    lines += prods
    write(d, name, "\n".join(lines) + "\n")
for s in species:
    ls = s["lsystem"]
    lsys("species-" + s["name"], ls["axiom"], ls["productions"], 4, ls.get("defines"), ls.get("ignore"), 7)
lsys("abop-1.24a", "F", ["F -> F[+F]F[-F]F"], 3)
lsys("abop-1.24d", "X", ["X -> F[+X]F[-X]+X", "F -> FF"], 4)
lsys("stochastic", "F", ["F -> F[+F]F : 0.33", "F -> F[-F]F : 0.33", "F -> F[-F] : 0.34"], 4, seed=5)
lsys("context", "baaaaaaaa", ["b < a -> b", "b -> a"], 6)
lsys("context-right", "A[B]C", ["A > [B]C -> X", "B < C -> Y"], 2)
lsys("parametric", "A(1,10)", ["A(x,y) : y <= 3 -> A(x*2,x+y)", "A(x,y) : y > 3 -> B(x)A(x/y,0)"], 6)
lsys("conditions", "A(1)", ["A(x) : x < lim -> A(x*r)F(x)"], 10, {"lim": 50, "r": 1.5})
lsys("ignore", "F+F-A", ["F < A -> B"], 1, ignore="+-")
lsys("turtle", "!(0.3)F(1)[&(30)F(0.5)]/(137.5)$F(0.7)[^F]|F\\(10)F", ["F(l) -> F(l*0.9)"], 2)
lsys("functions", "A(2)", ["A(x) -> F(sqrt(x)+exp(0)+log(x)+sin(x)+cos(x)+tan(x)+asin(0.5)+acos(0.5)+atan(x)+abs(-x)+floor(x)+ceil(x)+min(x,1)+max(x,1))A(x+1)"], 3)
lsys("moves", "f(1)F", ["F -> F[+F][-F]"], 3)

# lsystem_expr: expressions over x, y, l and a, b, r.
d = reset("lsystem_expr")
exprs = ["1", "x*2", "x + y * l", "-2^2", "2^3^2", "(x+1)/(y-3)", "a*b - r", "x < y && y <= l || !a",
         "x == 1.5 != 0", "sqrt(a) + exp(l) + log(a)", "sin(30)+cos(60)+tan(45)", "asin(0.5)+acos(b)+atan(x)",
         "abs(y) + floor(x) + ceil(x)", "min(x, y) * max(a, b)", ".5e-3 + 1E3 + 2.", "1/0", "log(-1)",
         "x ^ 0.5", "((((x))))", "- - + ! x", "a > b > r", "y >= -2 && l > 0 && x != 0"]
for i, e in enumerate(exprs):
    write(d, "expr-%02d" % i, e)
# plus the expressions the species presets use
n, seen = 0, set()
for s in species:
    names = "|".join(sorted(s["lsystem"].get("defines", {}), key=len, reverse=True))
    for p in s["lsystem"]["productions"]:
        for m in re.finditer(r"\(([^()]*(?:\([^()]*\)[^()]*)*)\)", p.split("->")[-1]):
            for arg in m.group(1).split(","):
                if n < 12 and any(c in arg for c in "*+/-"):
                    e = re.sub(r"\b(" + names + r")\b", "a", arg) if names else arg
                    e = re.sub(r"\bw\b", "y", e)  # formals l, w -> l, y
                    if e not in seen:
                        seen.add(e)
                        write(d, "species-%02d" % n, e)
                        n += 1
