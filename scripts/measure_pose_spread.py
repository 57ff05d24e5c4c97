#!/usr/bin/env python3
# The spread of 1.9 s orientation windows in the real recordings of tests/data
# (docs/calibration-fusion.md, "The pose limit from measured data"): the largest
# angle from a sample to the window mean, the statistic calibration.hpp limits.
# Run from the repository root: python3 scripts/measure_pose_spread.py
import math,csv
def norm(q):
    n=math.sqrt(sum(c*c for c in q)); return [c/n for c in q]
def mul(a,b):
    w1,x1,y1,z1=a; w2,x2,y2,z2=b
    return [w1*w2-x1*x2-y1*y2-z1*z2, w1*x2+x1*w2+y1*z2-z1*y2, w1*y2-x1*z2+y1*w2+z1*x2, w1*z2+x1*y2-y1*x2+z1*w2]
def conj(q): return [q[0],-q[1],-q[2],-q[3]]
def angle(a,b):
    d=abs(sum(x*y for x,y in zip(a,b))); return math.degrees(2*math.acos(min(1,d)))
def spread(qs):
    ref=qs[0]; acc=[0,0,0,0]
    for q in qs:
        s=1 if sum(x*y for x,y in zip(q,ref))>=0 else -1
        acc=[a+s*c for a,c in zip(acc,q)]
    m=norm(acc)
    return max(angle(m,q) for q in qs)
def windows(qs, n, step):
    return [spread(qs[i:i+n]) for i in range(0, len(qs)-n+1, step)]
def summary(name, v):
    v=sorted(v); print(f"{name}: windows {len(v)} min {v[0]:.2f} median {v[len(v)//2]:.2f} max {v[-1]:.2f} deg")
# KERAAL vicon: 60 Hz, 17 targets x (x y z qx qy qz qw)
rows=[list(map(float,l.split())) for l in open('tests/data/keraal_G3_vicon_ELK_P1T1.txt') if l.strip()]
names=["RightForearm","LeftForearm","RightArm","LeftArm","Chest"]
n=int(1.9*60)
for t,name in enumerate(names):
    qs=[norm([r[7*t+6],r[7*t+3],r[7*t+4],r[7*t+5]]) for r in rows]
    summary("KERAAL Vicon "+name+" (1.9 s windows)", windows(qs,n,6))
# Android phone drawing digit 0: ~52 Hz
qs=[]
for r in csv.DictReader(open('tests/data/android_rotvec_digit0.csv')):
    qs.append(norm([float(r['quaternion_w']),float(r['quaternion_x']),float(r['quaternion_y']),float(r['quaternion_z'])]))
summary("Android digit-0 drawing (1.9 s windows)", windows(qs,int(1.9*52),5))
# CMU 79_32 BVH: world orientation of each arm bone by forward kinematics (channels in file order).
lines=open('tests/data/cmu_79_32_chalkboard_writing.bvh').read().split('\n')
joints=[]; stack=[]; i=0
while not lines[i].strip().startswith('MOTION'):
    tok=lines[i].split()
    if tok and tok[0] in ('ROOT','JOINT'):
        joints.append({'name':tok[1],'parent':stack[-1] if stack else None,'channels':[]}); cur=len(joints)-1
    elif tok and tok[0]=='End':
        joints.append({'name':'end','parent':stack[-1],'channels':[]}); cur=len(joints)-1
    elif tok and tok[0]=='{': stack.append(cur)
    elif tok and tok[0]=='}': stack.pop()
    elif tok and tok[0]=='CHANNELS': joints[cur]['channels']=tok[2:]
    i+=1
rate=1/float(lines[i+2].split()[-1]); frames=[list(map(float,l.split())) for l in lines[i+3:] if l.strip()]
def axisq(ax,deg):
    h=math.radians(deg)/2; q=[math.cos(h),0,0,0]; q['XYZ'.index(ax)+1]=math.sin(h); return q
def world(frame):
    k=0; out=[]
    for j in joints:
        q=[1,0,0,0]
        for c in j['channels']:
            v=frame[k]; k+=1
            if c.endswith('rotation'): q=mul(q,axisq(c[0],v))
        out.append(mul(out[j['parent']],q) if j['parent'] is not None else q)
    return out
W=[world(f) for f in frames]
n=int(1.9*rate)
for name in ['LeftArm','LeftForeArm','RightArm','RightForeArm']:
    j=[x['name'] for x in joints].index(name)
    summary(f"CMU 79_32 {name} (1.9 s windows)", windows([norm(w[j]) for w in W], n, 12))
# Laban drawlines: Kinect positions only; the forearm direction (elbow -> wrist) spread, both arms.
rows=[l.rstrip(',\n').split(',') for l in open('tests/data/laban_kinect_drawlines.csv') if l.strip()]
def pos(r,j): return [float(r[1+4*j+c]) for c in range(3)]
def dspread(ds):
    m=[sum(d[c] for d in ds) for c in range(3)]; mn=math.sqrt(sum(c*c for c in m)); m=[c/mn for c in m]
    return max(math.degrees(math.acos(min(1,sum(a*b for a,b in zip(m,d))))) for d in ds)
for name,(e,w) in {'left forearm':(5,6),'right forearm':(9,10),'left upper arm':(4,5),'right upper arm':(8,9)}.items():
    ds=[]
    for r in rows:
        a=pos(r,e); b=pos(r,w); d=[y-x for x,y in zip(a,b)]; n_=math.sqrt(sum(c*c for c in d)); ds.append([c/n_ for c in d])
    v=[dspread(ds[i:i+57]) for i in range(0,len(ds)-57+1,3)]
    summary("Laban "+name+" direction (1.9 s windows)", v)
    print("   first window", round(v[0],2), "last", round(v[-1],2))
