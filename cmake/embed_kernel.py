#!/usr/bin/env python3
"""Flattens an OpenCL source (inlining its local #include "..." files) and writes a C++
file that embeds it with the SHA-256 of the flattened text, so that any change to any
included header changes the hash (part of every cache key).
usage: embed_kernel.py INPUT.cl OUTPUT.cpp SYMBOL [DEPFILE]"""
import hashlib, os, re, sys

INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"')


def flatten(path, stack=()):
    if path in stack:
        sys.exit(f"embed_kernel: include cycle through {path}")
    out, deps = [], {path}
    with open(path, encoding="utf-8") as f:
        for line in f:
            m = INCLUDE.match(line)
            if m:
                inc = os.path.realpath(os.path.join(os.path.dirname(path), m.group(1)))
                if not os.path.exists(inc):
                    sys.exit(f"embed_kernel: {path}: include not found: {m.group(1)}")
                text, sub = flatten(inc, stack + (path,))
                deps |= sub
                name = os.path.basename(inc)
                out.append(f"/* begin {name} */\n{text}/* end {name} */\n")
            else:
                out.append(line if line.endswith("\n") else line + "\n")
    return "".join(out), deps


def main():
    src, dst, sym = sys.argv[1:4]
    flat, deps = flatten(os.path.realpath(src))
    if ")CMKRN\"" in flat:
        sys.exit("embed_kernel: source contains the raw-string delimiter")
    digest = hashlib.sha256(flat.encode()).hexdigest()
    cpp = (f"// Generated from {os.path.basename(src)} by cmake/embed_kernel.py. Do not edit.\n"
           "namespace cambium::kernels {\n"
           f"extern const char* const {sym}_source;\nextern const char* const {sym}_sha256;\n"
           f"const char* const {sym}_source = R\"CMKRN({flat})CMKRN\";\n"
           f"const char* const {sym}_sha256 = \"{digest}\";\n}}\n")
    old = open(dst).read() if os.path.exists(dst) else None
    if old != cpp:
        with open(dst, "w") as f:
            f.write(cpp)
    if len(sys.argv) > 4:
        with open(sys.argv[4], "w") as f:
            f.write(dst + ": " + " ".join(sorted(deps)) + "\n")


main()
