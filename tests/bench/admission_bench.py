#!/usr/bin/env python3
"""Batch admission benchmark (not a test): the security review's heavy batch against a real
cambiumd on loopback.

 1. One batch of 1,000 copies of the review's spec (A(x) : x+x+...(60 terms) > 0 -> A(x)A(x),
    20 iterations) that differ only in turtle.angle: time to its answer (202 or 422).
 2. 16 such batches posted at once while /healthz is polled every 20 ms from another
    connection: the answers' statuses and times, and the /healthz latencies (max, p99).
 3. The same batch with 1,000 distinct derivations (each copy with its own define): the
    batch budget's 422 and its time.

usage: tests/bench/admission_bench.py [--build DIR]   (cambiumd from DIR, default build)
"""
import argparse, json, os, socket, subprocess, sys, tempfile, threading, time, http.client

ap = argparse.ArgumentParser()
ap.add_argument("--build", default=os.path.join(os.path.dirname(__file__), "..", "..", "build"))
ap.add_argument("--copies", type=int, default=1000)
args = ap.parse_args()
cambiumd = os.path.join(args.build, "server", "cambiumd", "cambiumd")

def heavy(angle, define=None):
    s = {"lsystem": {"axiom": "F A(1)", "productions": ["A(x) : " + "+".join(["x"] * 60) + " > 0 -> A(x)A(x)"],
                     "iterations": 20, "turtle": {"step": 0.5, "angle": angle, "width": 0.2}},
         "mesh": {"voxel_size": 0.02}}
    if define is not None:
        s["lsystem"]["defines"] = {"k": define}
    return s

cosmetic = json.dumps({"trees": [{"spec": heavy(20 + 0.001 * i)} for i in range(args.copies)]}).encode()
distinct = json.dumps({"trees": [{"spec": heavy(25, i)} for i in range(args.copies)]}).encode()

tmp = tempfile.mkdtemp(prefix="cambium-admission-")
env = dict(os.environ)
env.setdefault("POCL_CACHE_DIR", os.path.join(args.build, "pocl-cache"))
proc = subprocess.Popen([cambiumd, "--listen", "127.0.0.1:0", "--cache-dir", os.path.join(tmp, "cache"),
                         "--max-batches", "64"], stdout=subprocess.PIPE, stderr=open(os.path.join(tmp, "log"), "w"), env=env)
port = None
for line in proc.stdout:
    line = line.decode()
    if "127.0.0.1:" in line:
        port = int(line.rsplit(":", 1)[1].split()[0].strip("/"))
        break
assert port, "cambiumd printed no port"

def request(method, path, body=None, timeout=120):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    t0 = time.perf_counter()
    c.request(method, path, body=body, headers={"Content-Type": "application/json"} if body else {})
    r = c.getresponse()
    data = r.read()
    dt = time.perf_counter() - t0
    c.close()
    return r.status, dt, data, dict(r.getheaders())

for _ in range(600):  # ready: kernels built
    try:
        if request("GET", "/readyz", timeout=2)[0] == 200:
            break
    except OSError:
        pass
    time.sleep(0.1)

try:
    st, dt, data, h = request("POST", "/v1/batches", cosmetic)
    print(f"1. {args.copies} cosmetic copies: {st} in {dt*1000:.0f} ms ({h.get('Server-Timing', '')})")

    lat, stop = [], threading.Event()
    def poll():
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        while not stop.is_set():
            t0 = time.perf_counter()
            c.request("GET", "/healthz")
            c.getresponse().read()
            lat.append(time.perf_counter() - t0)
            time.sleep(0.02)
    p = threading.Thread(target=poll)
    p.start()
    time.sleep(0.2)
    results = [None] * 16
    def post(i):
        results[i] = request("POST", "/v1/batches", cosmetic)
    ts = [threading.Thread(target=post, args=(i,)) for i in range(16)]
    t0 = time.perf_counter()
    for t in ts: t.start()
    for t in ts: t.join()
    wall = time.perf_counter() - t0
    time.sleep(0.2)
    stop.set()
    p.join()
    lat.sort()
    statuses = {}
    for r in results: statuses[r[0]] = statuses.get(r[0], 0) + 1
    times = sorted(r[1] for r in results)
    print(f"2. 16 at once: statuses {statuses}, answers in {times[0]*1000:.0f}-{times[-1]*1000:.0f} ms "
          f"(all in {wall*1000:.0f} ms); /healthz {len(lat)} polls, p50 {lat[len(lat)//2]*1000:.1f} ms, "
          f"p99 {lat[min(len(lat)-1, int(len(lat)*0.99))]*1000:.1f} ms, max {lat[-1]*1000:.1f} ms")

    st, dt, data, h = request("POST", "/v1/batches", distinct)
    detail = json.loads(data).get("detail", "") if st == 422 else ""
    print(f"3. {args.copies} distinct derivations: {st} in {dt*1000:.0f} ms {json.loads(data).get('pointer', '') if st == 422 else ''} {detail[:160]}")
finally:
    proc.terminate()
    proc.wait(timeout=30)
