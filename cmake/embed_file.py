#!/usr/bin/env python3
"""Embeds any file into a C++ translation unit as a byte array with its length and the
SHA-256 of its content (used for proto/openapi.json, served at GET /openapi.json).
With --json the file must parse as JSON, so a broken document fails the build.
usage: embed_file.py [--json] INPUT OUTPUT.cpp NAMESPACE SYMBOL
Defines, in NAMESPACE: extern const unsigned char SYMBOL_data[]; extern const unsigned long
SYMBOL_size; extern const char* const SYMBOL_sha256;  (SYMBOL_data is NUL-terminated)."""
import hashlib, json, sys


def main():
    args = sys.argv[1:]
    check_json = False
    if args and args[0] == "--json":
        check_json, args = True, args[1:]
    if len(args) != 4:
        sys.exit(__doc__)
    src, dst, ns, sym = args
    data = open(src, "rb").read()
    if check_json:
        try:
            json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as e:
            sys.exit(f"embed_file: {src} is not valid JSON: {e}")
    digest = hashlib.sha256(data).hexdigest()
    rows = []
    for i in range(0, len(data), 20):
        rows.append("  " + ",".join(str(b) for b in data[i:i + 20]) + ",")
    cpp = (f"// Generated from {src.split('/')[-1]} by cmake/embed_file.py. Do not edit.\n"
           f"namespace {ns} {{\n"
           f"extern const unsigned char {sym}_data[];\n"
           f"extern const unsigned long {sym}_size;\n"
           f"extern const char* const {sym}_sha256;\n"
           f"const unsigned char {sym}_data[] = {{\n" + "\n".join(rows) + "\n  0};\n"
           f"const unsigned long {sym}_size = {len(data)}ul;\n"
           f"const char* const {sym}_sha256 = \"{digest}\";\n}}\n")
    old = None
    try:
        old = open(dst).read()
    except OSError:
        pass
    if old != cpp:
        with open(dst, "w") as f:
            f.write(cpp)


main()
