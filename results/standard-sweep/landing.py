"""Where a latch policy touched down, against the expert's start hover.

usage: landing.py TRUTH TRACES
  TRUTH:  the output of `cargo run --release -p hire-sim --example latch_truth`
  TRACES: a dir of t<seed>.txt files, each the output of
          `trace_episode hire latch <checkpoint> <seed>` (examples/examples/trace_episode.rs)
Prints per seed whether the first contact (|F| > 1.5 N) was on the plate or on top of the
arm (z > 1 cm), its arc (modulo the arms' 90°) and radial offset from the start hover
(mm; arc > 0 toward the arm), the handle's start angle, and the stage outcomes.
"""
import re, math, sys
truth_file, d = sys.argv[1], sys.argv[2]
truth={}
for l in open(truth_file):
    s=int(l.split()[0]); v=dict(re.findall(r'(\w+)=\(?([-\d.,]+)\)?',l))
    px,py=map(float,v['pivot'].split(',')); hx,hy=map(float,v['hover'].split(','))
    truth[s]=(px,py,float(v['theta0']),float(v['start_phi']),hx,hy)
n_arm=0; errs=[]
for s in range(1000000,1000020):
    L=open(f'{d}/t{s}.txt').read().splitlines()
    land=None
    for l in L:
        m=re.match(r't=([\d.]+) p=\(([-\d.]+),([-\d.]+),([-\d.]+)\) f=\(([-\d.]+),([-\d.]+),([-\d.]+)\)',l)
        if m:
            t,x,y,z,fx,fy,fz=map(float,m.groups())
            if (fx*fx+fy*fy+fz*fz)**.5>1.5: land=(t,x,y,z); break
    end=[l for l in L if l.startswith('end')]
    st=re.findall(r'name: "([\w-]+)", success: (\w+)', end[0]) if end else []
    px,py,th,sp,hx,hy=truth[s]
    if land is None: print(s,'no contact', st); continue
    t,x,y,z=land
    phi=math.atan2(y-py,x-px); r=math.hypot(x-px,y-py); r0=math.hypot(hx-px,hy-py)
    # modulo the arms' 90°: touching down behind the next arm of the cross works as well
    dphi=(phi-sp+math.pi/4)%(math.pi/2)-math.pi/4
    arm = z>0.01; n_arm+=arm; errs.append(dphi*r0*1000)
    print(s, 'arm-top' if arm else 'plate  ', f't={t:.2f} arc={dphi*r0*1000:+.1f}mm radial={(r-r0)*1000:+.1f}mm theta0={th:+.2f}', ' '.join(f"{a}={b[0]}" for a,b in st))
import statistics
print('arm-top', n_arm, 'arc rms', (sum(e*e for e in errs)/len(errs))**.5)
