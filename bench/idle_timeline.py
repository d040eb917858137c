#!/usr/bin/env python3
"""idle_timeline.py — where the threads of one surfstream run wait instead of working: runs the
command under `perf record` (cpu-clock samples + sched:sched_switch, needs root or
perf_event_paranoid <= -1), then prints per thread the wall seconds spent in TBB's idle spin
(switched out from sched_yield) and asleep (futex, I/O), and a timeline of buckets with each
thread's top stages (ld = dynamic loader, rd = read + bin, pp = per-particle pass, fld = field,
mc = marching cubes, enc = Draco, ...) and its idle/sleep share. Under load the shares stretch
with preemption, so compare runs on the same box close together (docs/performance.md).

  python3 bench/idle_timeline.py [--bucket 0.1] [--keep DIR] -- surfstream reconstruct ...
"""
import argparse
import collections
import os
import re
import subprocess
import sys
import tempfile

STAGES = (('_dl_', 'ld'), ('dl_main', 'ld'), ('read_and_bin', 'rd'), ('run_particle_pass', 'pp'),
          ('NeighborGrid', 'pp'), ('SphInverse', 'pp'), ('draco', 'enc'), ('march_cubes', 'mc'),
          ('sph_scatter', 'fld'), ('evaluate', 'fld'), ('gather', 'gat'), ('SpillBins', 'bin'),
          ('complete_frame', 'man'), ('write_chunk', 'wr'))


def parse(text):
    evs = []
    for blk in text.split('\n\n'):
        lines = blk.strip('\n').split('\n')
        if len(lines) < 2:
            continue
        m = re.match(r'\s*\S+\s+(\d+)\s+([\d.]+):\s+(\S+):\s*(.*)', lines[0])
        if m:
            stack = [x.strip().split(None, 1)[-1] for x in lines[1:]]
            evs.append((float(m.group(2)), int(m.group(1)), m.group(3), m.group(4), stack))
    evs.sort()
    return evs


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--bucket', type=float, default=0.1)
    ap.add_argument('--keep', help='keep perf.data and the script text here')
    ap.add_argument('cmd', nargs=argparse.REMAINDER)
    a = ap.parse_args()
    cmd = a.cmd[1:] if a.cmd and a.cmd[0] == '--' else a.cmd
    if not cmd:
        sys.exit('idle_timeline: give the command after --')
    work = a.keep or tempfile.mkdtemp(prefix='idle_timeline.')
    data = os.path.join(work, 'perf.data')
    subprocess.run(['perf', 'record', '-q', '-g', '-e', 'cpu-clock', '-F', '1000', '-e',
                    'sched:sched_switch', '-o', data, '--'] + cmd, check=True,
                   stdout=subprocess.DEVNULL)
    text = subprocess.run(['perf', 'script', '--no-inline', '-i', data, '-F',
                           'comm,tid,time,event,trace,ip,sym'], check=True, text=True,
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL).stdout
    evs = parse(text)
    t0, t1, B = evs[0][0], evs[-1][0], a.bucket
    nb = int((t1 - t0) / B) + 1
    tids = sorted(set(e[1] for e in evs if e[2] == 'cpu-clock'))
    yld = collections.defaultdict(lambda: [0.0] * nb)
    slp = collections.defaultdict(lambda: [0.0] * nb)
    ph = collections.defaultdict(lambda: [collections.Counter() for _ in range(nb)])

    def spread(arr, lo_t, hi_t):
        for k in range(int((lo_t - t0) / B), min(nb - 1, int((hi_t - t0) / B)) + 1):
            lo, hi = max(lo_t, t0 + k * B), min(hi_t, t0 + (k + 1) * B)
            if hi > lo:
                arr[k] += hi - lo
    last = {}
    for t, tid, e, tr, st in evs:
        if tid in last:
            ts, kind = last.pop(tid)
            if kind == 'Y':
                spread(yld[tid], ts, t)
            elif kind == 'S':
                spread(slp[tid], ts, t)
        if e.startswith('sched'):
            m = re.search(r'prev_state=(\S+)', tr)
            state = m.group(1) if m else 'R'
            last[tid] = (t, 'Y' if any('sched_yield' in f for f in st) else ('S' if state != 'R' else 'P'))
        else:
            j = ' '.join(st)
            name = next((n for key, n in STAGES if key in j), '?')
            ph[tid][int((t - t0) / B)][name] += 1
    print('span %.2f s; per thread: idle spin (sched_yield) / asleep, wall s' % (t1 - t0))
    for t in tids:
        print('  tid %d: %.3f / %.3f (%d samples)' % (t, sum(yld[t]), sum(slp[t]),
                                                  sum(sum(c.values()) for c in ph[t])))
    for k in range(nb):
        print('%6.2f ' % (k * B) + ' | '.join(
            '%-22s y%3.0f%% s%3.0f%%' % (','.join('%s%d' % x for x in ph[t][k].most_common(3)),
                                         100 * yld[t][k] / B, 100 * slp[t][k] / B) for t in tids))


if __name__ == '__main__':
    main()
