#!/usr/bin/env python3
# Functions longer than N lines (default 120) under a folder (default server): a rough
# brace-matching count, for the "no function over ~120 lines without a reason" rule.
# Usage: python3 tests/support/long_functions.py [N] [folder]
import re,sys,os
# crude: find function definitions at any indentation whose body spans > N lines via brace matching
N=int(sys.argv[1]) if len(sys.argv)>1 else 120
for root,_,files in os.walk(sys.argv[2] if len(sys.argv)>2 else 'server'):
  for f in files:
    if not f.endswith(('.cpp','.hpp','.inc','.cl','.h')): continue
    p=os.path.join(root,f); L=open(p,errors='replace').read().split('\n')
    i=0
    while i<len(L):
      l=L[i]
      m=re.match(r'^(\s*)(?!if|for|while|switch|else|do|return|namespace|struct|class|enum|union|extern)[A-Za-z_][\w:<>,\s\*&~]*\s[\*&]?~?[\w:]+\s*\([^;]*\)\s*(const)?\s*(override)?\s*(noexcept)?\s*(->\s*[\w:<>]+)?\s*\{\s*$',l)
      if m:
        ind=len(m.group(1)); depth=0; j=i
        while j<len(L):
          depth+=L[j].count('{')-L[j].count('}')
          if depth<=0 and j>i: break
          j+=1
        if j-i+1>N: print(f"{j-i+1:5d} {p}:{i+1} {l.strip()[:90]}")
        i=j if j-i+1>N else i+1
      else: i+=1
