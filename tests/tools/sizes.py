#!/usr/bin/env python3
"""Lists the Rust source files over 1,000 lines and the functions over 120 lines (docs/architecture.md).

usage: python3 tests/tools/sizes.py [--check] [ROOT]   (default: the repository)

--check: exit 1, naming each one, when a file or function over its limit is not listed as an
exception in docs/architecture.md's "Size limits" section (a line "- `path`" for a file,
"- `path` `function`" for a function, followed by its reason).
"""
import os,re,sys
args=[a for a in sys.argv[1:] if a != '--check']
check='--check' in sys.argv[1:]
root=args[0] if args else os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
big=[];fns=[]
for d,_,fs in os.walk(root):
    if '/target' in d or '/.venv' in d or '/.git' in d: continue
    for f in fs:
        if not f.endswith('.rs'): continue
        p=os.path.join(d,f); rel=os.path.relpath(p,root)
        lines=open(p).read().split('\n')
        n=len(lines)-(1 if lines[-1]=='' else 0)
        if n>1000: big.append((n,rel))
        # functions: line with 'fn name' at some indent, opening brace; count to matching closing brace at same indent
        i=0
        while i<len(lines):
            m=re.match(r'^(\s*)(pub(\([a-z]+\))? )?(const )?(unsafe )?(extern "C" )?fn (\w+)',lines[i])
            if m:
                ind=m.group(1); name=m.group(7)
                # find line where body ends: a line equal to ind+'}'
                j=i
                while j<len(lines) and not lines[j].rstrip().endswith('{') and not lines[j].rstrip().endswith(';'):
                    j+=1
                if j<len(lines) and lines[j].rstrip().endswith(';'):
                    i+=1; continue
                k=j+1
                while k<len(lines) and lines[k].rstrip()!=ind+'}':
                    k+=1
                ln=k-i+1
                if ln>120: fns.append((ln,rel,name,i+1))
                i=k+1; continue
            i+=1
big.sort(reverse=True); fns.sort(reverse=True)
print(len(big),'files >1000'); [print(' ',n,r) for n,r in big]
print(len(fns),'fns >120'); [print(' ',n,r,name,l) for n,r,name,l in fns]
if check:
    doc=open(os.path.join(root,'docs','architecture.md')).read()
    section=doc.split('## Size limits',1)[1].split('\n## ',1)[0] if '## Size limits' in doc else ''
    listed=set()
    for line in section.split('\n'):
        m=re.match(r'^- `([^`]+)`(?: `(\w+)`)?',line)
        if m: listed.add((m.group(1),m.group(2)))
    bad=[f'{r}: {n} lines, over 1,000' for n,r in big if (r,None) not in listed]
    bad+=[f'{r}:{l}: function {name} is {n} lines, over 120' for n,r,name,l in fns if (r,name) not in listed]
    for b in bad: print('sizes: '+b+' and not listed in docs/architecture.md (Size limits)',file=sys.stderr)
    sys.exit(1 if bad else 0)
