// Parametric L-systems (server/lsystem): expressions, module strings, productions,
// contexts, stochastic choice by seed, and every error and limit case.
#include <gtest/gtest.h>

#include <cstdio>
#include <functional>

#include <nlohmann/json.hpp>

#include "core/problem.hpp"
#include "lsystem/lsystem.hpp"
#include "expect_problem.hpp"

using namespace cambium;
using namespace cambium::lsystem;

namespace {

LSystem make(const std::string& axiom, const std::vector<std::string>& prods,
             std::map<std::string, double> defines = {}, std::string ignore = {}) {
    Source src;
    src.axiom = axiom;
    src.axiom_pointer = "/lsystem/axiom";
    for (std::size_t i = 0; i < prods.size(); ++i)
        src.productions.push_back(parse_production(prods[i], "/lsystem/productions/" + std::to_string(i)));
    src.defines = std::move(defines);
    src.ignore = std::move(ignore);
    return compile(src);
}

std::string run(const LSystem& sys, int n, std::uint64_t seed = 1, Limits lim = {}) {
    return to_string(derive(sys, n, seed, lim));
}

using test::expect_problem;

std::size_t count(const ModuleString& s, char c) {
    std::size_t n = 0;
    for (const auto& m : s) n += m.symbol == c;
    return n;
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Expressions

TEST(Expr, Arithmetic) {
    EXPECT_DOUBLE_EQ(evaluate("1 + 2 * 3", {}), 7);
    EXPECT_DOUBLE_EQ(evaluate("(1 + 2) * 3", {}), 9);
    EXPECT_DOUBLE_EQ(evaluate("2 ^ 3 ^ 2", {}), 512);  // right-assoc
    EXPECT_DOUBLE_EQ(evaluate("-2 ^ 2", {}), -4);
    EXPECT_DOUBLE_EQ(evaluate("2 ^ -1", {}), 0.5);
    EXPECT_DOUBLE_EQ(evaluate("10 - 4 - 3", {}), 3);
    EXPECT_DOUBLE_EQ(evaluate("8 / 4 / 2", {}), 1);
    EXPECT_DOUBLE_EQ(evaluate("--3", {}), 3);
    EXPECT_DOUBLE_EQ(evaluate(".5 + 1e-1 + 2.E1", {}), 20.6);
    EXPECT_DOUBLE_EQ(evaluate("x * y + z", {{"x", 2}, {"y", 3}, {"z", 1}}), 7);
}

TEST(Expr, LogicAndComparisons) {
    EXPECT_EQ(evaluate("1 < 2", {}), 1);
    EXPECT_EQ(evaluate("2 <= 2", {}), 1);
    EXPECT_EQ(evaluate("1 > 2", {}), 0);
    EXPECT_EQ(evaluate("2 >= 3", {}), 0);
    EXPECT_EQ(evaluate("2 == 2", {}), 1);
    EXPECT_EQ(evaluate("2 != 2", {}), 0);
    EXPECT_EQ(evaluate("1 && 0 || 1", {}), 1);
    EXPECT_EQ(evaluate("!0", {}), 1);
    EXPECT_EQ(evaluate("!(1 < 2)", {}), 0);
    EXPECT_EQ(evaluate("1 + 1 > 1 && 2 * 2 == 4", {}), 1);
    // Short-circuit: the division is never evaluated.
    EXPECT_EQ(evaluate("x != 0 && 1 / x > 2", {{"x", 0}}), 0);
    EXPECT_EQ(evaluate("x == 0 || 1 / x > 2", {{"x", 0}}), 1);
}

TEST(Expr, Functions) {
    EXPECT_NEAR(evaluate("sin(30)", {}), 0.5, 1e-12);
    EXPECT_NEAR(evaluate("cos(60)", {}), 0.5, 1e-12);
    EXPECT_NEAR(evaluate("tan(45)", {}), 1, 1e-12);
    EXPECT_NEAR(evaluate("asin(0.5)", {}), 30, 1e-9);
    EXPECT_NEAR(evaluate("acos(0.5)", {}), 60, 1e-9);
    EXPECT_NEAR(evaluate("atan(1)", {}), 45, 1e-9);
    EXPECT_DOUBLE_EQ(evaluate("sqrt(16)", {}), 4);
    EXPECT_NEAR(evaluate("log(exp(2))", {}), 2, 1e-12);
    EXPECT_DOUBLE_EQ(evaluate("abs(-3) + floor(2.7) + ceil(2.1)", {}), 8);
    EXPECT_DOUBLE_EQ(evaluate("min(3, 4) + max(3, 4)", {}), 7);
    EXPECT_DOUBLE_EQ(evaluate("max(min(1,2), -5)", {}), 1);
}

TEST(Expr, Errors) {
    const std::string ptr = "/p/0";
    auto ev = [&](const char* t, std::map<std::string, double> v = {}) {
        return [=] { evaluate(t, v, ptr); };
    };
    expect_problem(ev("1 / 0"), "invalid-lsystem", "division by zero", ptr);
    expect_problem(ev("1 / (x - x)", {{"x", 3}}), "invalid-lsystem", "division by zero", ptr);
    expect_problem(ev("sqrt(-1)"), "invalid-lsystem", "sqrt", ptr);
    expect_problem(ev("log(0)"), "invalid-lsystem", "log", ptr);
    expect_problem(ev("asin(2)"), "invalid-lsystem", "asin", ptr);
    expect_problem(ev("exp(1000)"), "invalid-lsystem", "non-finite", ptr);
    expect_problem(ev("10 ^ 400"), "invalid-lsystem", "non-finite", ptr);
    expect_problem(ev("(-8) ^ 0.5"), "invalid-lsystem", "non-finite", ptr);
    expect_problem(ev("1e999"), "invalid-lsystem", "out of range", ptr);
    expect_problem(ev("q + 1"), "invalid-lsystem", "unknown variable 'q'", ptr);
    expect_problem(ev("foo(1)"), "invalid-lsystem", "unknown function 'foo'", ptr);
    expect_problem(ev("1 +"), "invalid-lsystem", "unexpected end", ptr);
    expect_problem(ev("(1 + 2"), "invalid-lsystem", "missing ')'", ptr);
    expect_problem(ev("1 + 2)"), "invalid-lsystem", "unexpected", ptr);
    expect_problem(ev(""), "invalid-lsystem", "empty expression", ptr);
    expect_problem(ev("min(1)"), "invalid-lsystem", "two arguments", ptr);
    expect_problem(ev("sin(1, 2)"), "invalid-lsystem", "one argument", ptr);
    expect_problem(ev("1 $ 2"), "invalid-lsystem", "unexpected", ptr);
    expect_problem(ev("."), "invalid-lsystem", "malformed number", ptr);
    // Deep nesting is refused, not a stack overflow.
    const std::string deep = std::string(100000, '(') + "1" + std::string(100000, ')');
    expect_problem([&] { evaluate(deep, {}, ptr); }, "invalid-lsystem", "nested too deeply", ptr);
    const std::string negs = std::string(100000, '-') + "1";
    expect_problem([&] { evaluate(negs, {}, ptr); }, "invalid-lsystem", "nested too deeply", ptr);
    // So is a long operator chain, which nests no parenthesis but builds a tree as deep as
    // it is long (200,000 terms overflowed the stack in eval; regression input of fuzz_lsystem_expr).
    auto chain = [](int terms, const char* op) {
        std::string s = "1";
        for (int i = 1; i < terms; ++i) s += op + std::string("1");
        return s;
    };
    EXPECT_EQ(evaluate(chain(1000, "+"), {}, ptr), 1000);
    EXPECT_EQ(evaluate(chain(1000, "*"), {}, ptr), 1);
    expect_problem([&] { evaluate(chain(1001, "+"), {}, ptr); }, "invalid-lsystem", "too deep", ptr);
    expect_problem([&] { evaluate(chain(200000, "-"), {}, ptr); }, "invalid-lsystem", "too deep", ptr);
    expect_problem([&] { evaluate(chain(200000, "&&"), {}, ptr); }, "invalid-lsystem", "too deep", ptr);
}

// Details quote the caller's text; they must stay valid UTF-8 (the problem document is
// JSON, and nlohmann's dump() throws on invalid UTF-8), also where a quote is clipped
// inside a multi-byte character (found by fuzz_lsystem / fuzz_lsystem_expr).
TEST(Expressions, ProblemDetailsAreValidUtf8) {
    auto detail_of = [](const std::function<void()>& f) {
        try {
            f();
        } catch (const Problem& p) {
            return p.detail;
        }
        ADD_FAILURE() << "no Problem thrown";
        return std::string();
    };
    const std::string bad_byte = detail_of([] { parse_module_string("F\xa4", {}, "/lsystem/axiom"); });
    EXPECT_NE(bad_byte.find("\xEF\xBF\xBD"), std::string::npos) << bad_byte;  // U+FFFD for the stray byte
    EXPECT_NO_THROW((void)nlohmann::json(bad_byte).dump());
    const std::string expr = detail_of([] { evaluate("l*a\xff\xff", {{"l", 1}, {"a", 2}}); });
    EXPECT_NO_THROW((void)nlohmann::json(expr).dump()) << expr;
    // 199 ASCII bytes, then a two-byte character that the 200-byte quote cuts in half.
    const std::string clipped = detail_of([] { parse_module_string(std::string(199, 'A') + "\xc3\xa9(", {}, "/lsystem/axiom"); });
    EXPECT_NO_THROW((void)nlohmann::json(clipped).dump()) << clipped;
}

// ---------------------------------------------------------------------------------------
// Module strings

TEST(Modules, ParseAndFormat) {
    const auto s = parse_module_string("A(1,10)F(l)[&(a0)B(l*r2,w*wr)]/(d)A(l*r1,w*wr)",
                                       {{"l", 2}, {"a0", 45}, {"r1", 0.5}, {"r2", 0.25}, {"w", 4}, {"wr", 0.5}, {"d", 137.5}},
                                       "/axiom");
    ASSERT_EQ(s.size(), 8u);
    EXPECT_EQ(to_string(s), "A(1,10)F(2)[&(45)B(0.5,2)]/(137.5)A(1,2)");
    EXPECT_EQ(s[0].symbol, 'A');
    EXPECT_EQ(s[0].params, (std::vector<double>{1, 10}));
    EXPECT_EQ(s[3].symbol, '&');
    const auto t = parse_module_string(" F ! ( 2 ) $ + - \\ / | ^ & % ~ ", {}, "");
    EXPECT_EQ(to_string(t), "F!(2)$+-\\/|^&%~");
    EXPECT_EQ(to_string(parse_module_string("A(-0)B(min(1,2))", {}, "")), "A(0)B(1)");
}

TEST(Modules, Errors) {
    const std::string ptr = "/axiom";
    auto ps = [&](const char* t) { return [=] { parse_module_string(t, {}, ptr); }; };
    expect_problem(ps("A[B"), "invalid-lsystem", "unbalanced '['", ptr);
    expect_problem(ps("A]B["), "invalid-lsystem", "unbalanced ']'", ptr);
    expect_problem(ps("A(1"), "invalid-lsystem", "unbalanced parentheses", ptr);
    expect_problem(ps("A(1))"), "invalid-lsystem", "not a module symbol", ptr);
    expect_problem(ps("A(1,)"), "invalid-lsystem", "empty parameter", ptr);
    expect_problem(ps("A()"), "invalid-lsystem", "empty parameter", ptr);
    expect_problem(ps("[(1)]"), "invalid-lsystem", "takes no parameters", ptr);
    expect_problem(ps("A<B"), "invalid-lsystem", "not a module symbol", ptr);
    expect_problem(ps("A(x)"), "invalid-lsystem", "unknown variable 'x'", ptr);
    expect_problem(ps("A(1/0)"), "invalid-lsystem", "division by zero", ptr);
}

// ---------------------------------------------------------------------------------------
// Productions

TEST(Productions, TextForm) {
    auto p = parse_production("A(x) < B(y) > C(z) : x + z > y -> B(x+y+z) : 0.25", "/p/3");
    EXPECT_EQ(p.predecessor, "A(x) < B(y) > C(z)");
    EXPECT_EQ(p.condition, "x + z > y");
    EXPECT_EQ(p.successor, "B(x+y+z)");
    ASSERT_TRUE(p.probability.has_value());
    EXPECT_EQ(*p.probability, "0.25");
    EXPECT_EQ(p.pointer, "/p/3");
    p = parse_production("F->F+F", "");
    EXPECT_EQ(p.predecessor, "F");
    EXPECT_EQ(p.condition, "");
    EXPECT_EQ(p.successor, "F+F");
    EXPECT_FALSE(p.probability.has_value());
    p = parse_production("-->+", "");  // predecessor '-'
    EXPECT_EQ(p.predecessor, "-");
    EXPECT_EQ(p.successor, "+");
    p = parse_production("A : * -> ", "");  // empty successor erases
    EXPECT_EQ(p.condition, "*");
    EXPECT_EQ(p.successor, "");
}

TEST(Productions, Errors) {
    const std::string p0 = "/lsystem/productions/0";
    auto mk = [&](std::vector<std::string> prods, std::map<std::string, double> d = {}) {
        return [=] { make("A", prods, d); };
    };
    expect_problem([&] { parse_production("A B", p0); }, "invalid-lsystem", "no '->'", p0);
    expect_problem([&] { parse_production("A : -> B", p0); }, "invalid-lsystem", "empty condition", p0);
    expect_problem([&] { parse_production("A -> B :", p0); }, "invalid-lsystem", "empty probability", p0);
    expect_problem(mk({"A B -> C"}), "invalid-lsystem", "exactly one module", p0);
    expect_problem(mk({" -> C"}), "invalid-lsystem", "exactly one module", p0);
    expect_problem(mk({"[ -> C"}), "invalid-lsystem", "bracket cannot be a predecessor", p0);
    expect_problem(mk({"A(x,x) -> C"}), "invalid-lsystem", "appears twice", p0);
    expect_problem(mk({"B(x) < A(x) -> C"}), "invalid-lsystem", "appears twice", p0);
    expect_problem(mk({"A(1) -> C"}), "invalid-lsystem", "not a name", p0);
    expect_problem(mk({"A(sin) -> C"}), "invalid-lsystem", "function name", p0);
    expect_problem(mk({"A(x) -> B(y)"}), "invalid-lsystem", "unknown variable 'y'", p0);
    expect_problem(mk({"A(x) : y > 1 -> B"}), "invalid-lsystem", "unknown variable 'y'", p0);
    expect_problem(mk({"A -> B[C"}), "invalid-lsystem", "unbalanced '['", p0);
    expect_problem(mk({"A -> B]C["}), "invalid-lsystem", "unbalanced ']'", p0);
    expect_problem(mk({"[B] < A -> C"}), "invalid-lsystem", "brackets are not allowed", p0);
    expect_problem(mk({"B < C < A -> C"}), "invalid-lsystem", "more than one '<'", p0);
    expect_problem(mk({"A > B > C -> C"}), "invalid-lsystem", "more than one '>'", p0);
    expect_problem(mk({" < A -> C"}), "invalid-lsystem", "empty context", p0);
    expect_problem(mk({"A -> B : 0"}), "invalid-lsystem", "must be > 0", p0);
    expect_problem(mk({"A -> B : -1"}), "invalid-lsystem", "must be > 0", p0);
    expect_problem(mk({"A -> B : p"}), "invalid-lsystem", "unknown variable 'p'", p0);
    expect_problem(mk({"A -> B", "A -> C : 1/0"}), "invalid-lsystem", "division by zero",
                   "/lsystem/productions/1");
    // Defines are visible in productions.
    EXPECT_NO_THROW(make("A", {"A -> B : p"}, {{"p", 0.5}}));
    // Bad axiom / defines / ignore.
    expect_problem([] { make("", {}); }, "invalid-lsystem", "empty axiom", "/lsystem/axiom");
    expect_problem([] { make("A", {}, {{"2x", 1}}); }, "invalid-lsystem", "not a name", "/lsystem/axiom");
    expect_problem([] { make("A", {}, {}, "["); }, "invalid-lsystem", "cannot be ignored", "/lsystem/axiom");
}

// A runtime error during rewriting names the production.
TEST(Productions, RuntimeErrorNamesProduction) {
    const auto sys = make("A(0)", {"A(x) : x > 5 -> B", "A(x) -> A(1/x)"});
    expect_problem([&] { derive(sys, 1, 0, {}); }, "invalid-lsystem", "division by zero", "/lsystem/productions/1");
    const auto sys2 = make("A(2)", {"A(x) -> A(x*x)"});
    expect_problem([&] { derive(sys2, 12, 0, {}); }, "invalid-lsystem", "non-finite", "/lsystem/productions/0");
}

// ---------------------------------------------------------------------------------------
// Rewriting: known systems

// ABOP section 1.10.1 (parametric OL-system example, p. 43).
TEST(Rewrite, AbopParametricExample) {
    const auto sys = make("B(2)A(4,4)", {
        "A(x,y) : y <= 3 -> A(x*2,x+y)",
        "A(x,y) : y > 3 -> B(x)A(x/y,0)",
        "B(x) : x < 1 -> C",
        "B(x) : x >= 1 -> B(x-1)",
    });
    EXPECT_EQ(run(sys, 0), "B(2)A(4,4)");
    EXPECT_EQ(run(sys, 1), "B(1)B(4)A(1,0)");
    EXPECT_EQ(run(sys, 2), "B(0)B(3)A(2,1)");
    EXPECT_EQ(run(sys, 3), "CB(2)A(4,3)");
    EXPECT_EQ(run(sys, 4), "CB(1)A(8,7)");
    EXPECT_EQ(run(sys, 5), "CB(0)B(8)A(1.1428571428571428,0)");
    EXPECT_EQ(run(sys, 6), "CCB(7)A(2.2857142857142856,1.1428571428571428)");
}

// Module counts: L(n+1) = L(n) + F(n) * (|succ| - 1), F(n+1) = F(n) * #F(succ).
void expect_counts(const std::string& axiom, const std::string& succ, int n) {
    const auto sys = make(axiom, {"F -> " + succ});
    const auto s0 = parse_module_string(axiom, {}, "");
    const auto sx = parse_module_string(succ, {}, "");
    std::size_t len = s0.size(), fs = count(s0, 'F');
    for (int i = 0; i <= n; ++i) {
        const auto s = derive(sys, i, 0, {});
        EXPECT_EQ(s.size(), len) << axiom << " / " << succ << " step " << i;
        EXPECT_EQ(count(s, 'F'), fs) << axiom << " / " << succ << " step " << i;
        len += fs * (sx.size() - 1);
        fs *= count(sx, 'F');
    }
}

TEST(Rewrite, KochCounts) {
    // ABOP fig. 1.9b-like: F -> F+F-F-F+F from F: 1, 9, 49, 249, 1249.
    const auto sys = make("F", {"F -> F+F-F-F+F"});
    EXPECT_EQ(derive(sys, 1, 0, {}).size(), 9u);
    EXPECT_EQ(derive(sys, 2, 0, {}).size(), 49u);
    EXPECT_EQ(derive(sys, 3, 0, {}).size(), 249u);
    EXPECT_EQ(derive(sys, 4, 0, {}).size(), 1249u);
    EXPECT_EQ(to_string(derive(sys, 1, 0, {})), "F+F-F-F+F");
    // Quadratic Koch island (ABOP fig. 1.7b).
    expect_counts("F-F-F-F", "F+FF-FF-F-F+F+FF-F-F+F+FF+FF-F", 3);
    // Bracketed plant (ABOP fig. 1.24a and 1.24b).
    expect_counts("F", "F[+F]F[-F]F", 4);
    expect_counts("F", "F[+F]F[-F][F]", 4);
}

TEST(Rewrite, FirstMatchWinsAndCopy) {
    const auto sys = make("A(1)A(5)BX", {"A(x) : x > 3 -> P", "A(x) -> Q(x)", "A(x) -> R", "B -> "});
    EXPECT_EQ(run(sys, 1), "Q(1)PX");
    // Arity must match: A() with no params is not A(x).
    const auto sys2 = make("AA(1)", {"A(x) -> B(x)"});
    EXPECT_EQ(run(sys2, 1), "AB(1)");
    // Defines in successors and conditions.
    const auto sys3 = make("A(1)", {"A(x) : x < lim -> A(x*r)"}, {{"lim", 10}, {"r", 3}});
    EXPECT_EQ(run(sys3, 3), "A(27)");
    EXPECT_EQ(run(sys3, 5), "A(27)");
}

// ---------------------------------------------------------------------------------------
// Context

TEST(Context, SignalPropagation) {
    // ABOP section 1.8: a signal travels right along a filament.
    const auto sys = make("baaaa", {"b < a -> b", "b -> a"});
    EXPECT_EQ(run(sys, 1), "abaaa");
    EXPECT_EQ(run(sys, 2), "aabaa");
    EXPECT_EQ(run(sys, 4), "aaaab");
    const auto back = make("aaaab", {"a > b -> b", "b -> a"});
    EXPECT_EQ(run(back, 2), "aabaa");
}

TEST(Context, BracketsAreSkipped) {
    // Left context walks towards the root: over sibling branches, out of the own branch.
    EXPECT_EQ(run(make("A[B]C", {"A < C -> X"}), 1), "A[B]X");
    EXPECT_EQ(run(make("A[B]C", {"A < B -> Y"}), 1), "A[Y]C");
    EXPECT_EQ(run(make("A[B][D]C", {"A < D -> Y"}), 1), "A[B][Y]C");
    EXPECT_EQ(run(make("A[B]C", {"B < C -> X"}), 1), "A[B]C");
    // Right context skips branches, and stops at the end of the own branch.
    EXPECT_EQ(run(make("A[B]C", {"A > C -> X"}), 1), "X[B]C");
    EXPECT_EQ(run(make("A[B]C", {"B > C -> X"}), 1), "A[B]C");
    EXPECT_EQ(run(make("A[B]C", {"A > [B]C -> X"}), 1), "X[B]C");
    EXPECT_EQ(run(make("A[B]C", {"A > [B -> X"}), 1), "X[B]C");
    EXPECT_EQ(run(make("A[B]C", {"A > [C -> X"}), 1), "A[B]C");
    // ABOP p. 32: BC < S > G[H]M matches S in ABC[DE][SG[HI[JK]L]MNO].
    EXPECT_EQ(run(make("ABC[DE][SG[HI[JK]L]MNO]", {"BC < S > G[H]M -> X"}), 1), "ABC[DE][XG[HI[JK]L]MNO]");
    EXPECT_EQ(run(make("ABC[DE][SG[HI[JK]L]MNO]", {"BD < S > G -> X"}), 1), "ABC[DE][SG[HI[JK]L]MNO]");
    EXPECT_EQ(run(make("ABC[DE][SG[HI[JK]L]MNO]", {"S > GM -> X"}), 1), "ABC[DE][XG[HI[JK]L]MNO]");
}

TEST(Context, IgnoreAndParameters) {
    EXPECT_EQ(run(make("b+-a", {"b < a -> b"}), 1), "b+-a");
    EXPECT_EQ(run(make("b+-a", {"b < a -> b"}, {}, "+-"), 1), "b+-b");
    EXPECT_EQ(run(make("F(1)+[F(2)]F(3)", {"F(x) < F(y) -> F(x+y)"}, {}, "+"), 1), "F(1)+[F(3)]F(4)");
    const auto sys = make("A(1)B(5)C(3)A(1)B(1)C(1)", {"A(x) < B(y) > C(z) : x + z > y -> B(x+y+z)"});
    EXPECT_EQ(run(sys, 1), "A(1)B(5)C(3)A(1)B(3)C(1)");
}

// ---------------------------------------------------------------------------------------
// Stochastic

TEST(Stochastic, ReproducibleBySeed) {
    const auto sys = make("F", {"F -> F[+F]F : 0.33", "F -> F[-F]F : 0.33", "F -> F[+F][-F] : 0.34"});
    for (std::uint64_t seed : {1ull, 42ull, 0x9E3779B97F4A7C15ull}) {
        std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
        const auto a = run(sys, 4, seed), b = run(sys, 4, seed);
        EXPECT_EQ(a, b) << "seed " << seed;
    }
    EXPECT_NE(run(sys, 5, 1), run(sys, 5, 2));
    // The SplitMix64 stream itself is fixed (reference values of splitmix64 with seed 0).
    SplitMix64 r(0);
    EXPECT_EQ(r.next(), 0xE220A8397B1DCDAFull);
    EXPECT_EQ(r.next(), 0x6E789E6AA1B965F4ull);
}

TEST(Stochastic, FrequenciesFollowWeights) {
    const std::uint64_t seed = 7;
    std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
    Source src;
    src.axiom = std::string(20000, 'A');
    src.productions = {parse_production("A -> B : 1", ""), parse_production("A -> C : w", ""),
                       parse_production("A -> D", "")};  // deterministic: never a candidate
    src.defines = {{"w", 3}};
    const auto s = derive(compile(src), 1, seed, {});
    const double b = static_cast<double>(count(s, 'B')), c = static_cast<double>(count(s, 'C'));
    EXPECT_EQ(count(s, 'D'), 0u);
    EXPECT_NEAR(b / 20000, 0.25, 0.02);
    EXPECT_NEAR(c / 20000, 0.75, 0.02);
}

TEST(Stochastic, ConditionsFilterCandidates) {
    const std::uint64_t seed = 3;
    std::printf("seed %llu\n", static_cast<unsigned long long>(seed));
    const auto sys = make("A(1)A(5)A(1)A(5)", {"A(x) : x > 3 -> B : 0.5", "A(x) -> C : 0.5", "A(x) : x > 3 -> D : 0.5"});
    const auto s = derive(sys, 1, seed, {});
    // A(1) only matches the C rule; A(5) is B, C or D.
    EXPECT_EQ(s[0].symbol, 'C');
    EXPECT_EQ(s[2].symbol, 'C');
}

// ---------------------------------------------------------------------------------------
// Limits

TEST(Limits, Iterations) {
    const auto sys = make("F", {"F -> FF"});
    Limits lim;
    lim.max_iterations = 5;
    EXPECT_EQ(derive(sys, 5, 0, lim).size(), 32u);
    expect_problem([&] { derive(sys, 6, 0, lim, "/lsystem/iterations"); }, "limit-exceeded", "max_iterations", "/lsystem/iterations");
}

TEST(Limits, ModulesPredictedBeforeBuilding) {
    const auto sys = make("F", {"F -> FF"});
    Limits lim;
    lim.max_modules = 64;
    EXPECT_EQ(derive(sys, 6, 0, lim).size(), 64u);  // exactly at the limit is fine
    expect_problem([&] { derive(sys, 7, 0, lim, "/lsystem"); }, "limit-exceeded", "max_modules 64", "/lsystem");
    // Exponential growth with the default limit stops quickly instead of exhausting memory.
    const auto boom = make("F", {"F -> FFFFFFFFFFFFFFFF"});
    expect_problem([&] { derive(boom, 60, 0, {}); }, "limit-exceeded", "max_modules");
    // The axiom itself.
    lim.max_modules = 3;
    expect_problem([&] { derive(make("FFFF", {}), 0, 0, lim); }, "limit-exceeded", "axiom");
}

// Context scans count as work (seen while writing fuzz_lsystem): skipping a run of
// ignored symbols, or the rest of a branch, is linear in its length from every module
// that scans it, so the step is quadratic in the string length; a 1 MB request took
// hours over 64 iterations before the visited modules were charged to max_work.
TEST(Limits, ContextScansCountAsWork) {
    Limits lim;
    lim.max_work = 10'000'000;
    // Each '+' (ignored) looks right past all the others for a B.
    const auto scan = make(std::string(20000, '+'), {"+ > B -> X"}, {}, "+");
    expect_problem([&] { derive(scan, 1, 0, lim, "/lsystem/iterations"); }, "limit-exceeded", "max_work 10000000",
                   "/lsystem/iterations");
    const auto scan_left = make("B" + std::string(20000, '+'), {"B < + -> X"}, {}, "+");
    expect_problem([&] { derive(scan_left, 1, 0, lim); }, "limit-exceeded", "max_work");
    // A right context ']' skipping the rest of a long branch, from every module in it.
    const auto branch = make("[" + std::string(20000, 'A') + "]", {"A > ] -> X"});
    expect_problem([&] { derive(branch, 1, 0, lim); }, "limit-exceeded", "max_work");
    // Context systems of the same size whose scans are short stay far below it.
    std::string pairs;
    for (int i = 0; i < 5000; ++i) pairs += "A+B";
    const auto linear = derive(make(pairs, {"A > B -> X"}, {}, "+"), 1, 0, lim);
    ASSERT_EQ(linear.size(), 15000u);
    EXPECT_EQ(linear[0].symbol, 'X');
    Limits tight;
    tight.max_work = 200000;
    const auto ctx = make("A" + std::string(20000, 'B'), {"A < B -> A", "A -> B"});
    EXPECT_EQ(derive(ctx, 1, 0, tight).size(), 20001u);
}

TEST(Limits, Depth) {
    const auto sys = make("A", {"A -> [A]"});
    Limits lim;
    lim.max_depth = 4;
    EXPECT_EQ(run(sys, 4, 0, lim), "[[[[A]]]]");
    expect_problem([&] { derive(sys, 5, 0, lim); }, "limit-exceeded", "max_depth 4");
    expect_problem([&] { derive(make("[[[[[A]]]]]", {}), 0, 0, lim); }, "limit-exceeded", "max_depth 4");
}

TEST(Limits, WorkIsChargedBeforeItIsDone) {
    // F -> FF: per module one production tried and two modules written; 3 steps are
    // 1x3 + 2x3 + 4x3 = 21 units.
    const auto sys = make("F", {"F -> FF"});
    Limits lim;
    lim.max_work = 21;
    EXPECT_EQ(derive(sys, 3, 0, lim).size(), 8u);
    lim.max_work = 20;
    expect_problem([&] { derive(sys, 3, 0, lim, "/lsystem/iterations"); }, "limit-exceeded", "max_work 20",
                   "/lsystem/iterations");
    // Expression nodes count: A(x) -> A(x+1) is 1 (tried) + 1 (module) + 3 (x, 1, +) per step.
    const auto counter = make("A(0)", {"A(x) -> A(x+1)"});
    lim.max_work = 50;
    EXPECT_EQ(run(counter, 10, 0, lim), "A(10)");
    lim.max_work = 49;
    expect_problem([&] { derive(counter, 10, 0, lim); }, "limit-exceeded", "max_work");
    // A string that stays short but carries a heavy expression: refused by the work
    // budget long before max_modules would stop it.
    std::string sum = "x";
    for (int i = 0; i < 900; ++i) sum += "+1";  // under the 1000-operation expression height
    lim = {};
    lim.max_work = 100000;
    expect_problem([&] { derive(make("A(0)", {"A(x) -> A(" + sum + ")A(" + sum + ")"}), 20, 0, lim); },
                   "limit-exceeded", "max_work");
    // Many productions tried on every module count too.
    std::vector<std::string> prods(5000, "B -> C");
    prods.push_back("F -> FF");
    expect_problem([&] { derive(make("F", prods), 12, 0, lim); }, "limit-exceeded", "max_work");
}

TEST(Limits, NegativeIterations) {
    expect_problem([] { derive(make("A", {}), -1, 0, {}); }, "invalid-lsystem", "iterations");
}
