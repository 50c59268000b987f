#!/usr/bin/env python3
"""Compares two run folders of the rig, and optionally per-tick torque logs (issue 14, item 7).

    python3 services/link/python/compare.py RUN_A RUN_B [--torque-log LOG_B]

- `records.csv`, column by column: cells that differ, max |a - b|, max |a - b| / |a|;
- `result.json`: the final errors, `final_polar` (bits), max pointing error, max torque;
- with `--torque-log` (written by `attitude_target.py --torque-log` in run B): each tick's
  torque command against the torque of RUN_A's `records.csv` row of the same tick (run A
  recorded every tick, `record_every_s = control_period_s`, ideal wheels: the applied
  torque is the command), and against RUN_B's row (a check of the alignment).

Prints a table and, with `--json`, one JSON line; exit 0 whatever the differences.
"""

import argparse
import csv
import json
import math
import os
import sys


def rows(path):
    with open(path) as f:
        r = csv.reader(f)
        head = next(r)
        return head, [row for row in r]


def diff(a, b):
    """(max abs, max rel, differing) over pairs of floats."""
    ma, mr, n = 0.0, 0.0, 0
    for x, y in zip(a, b):
        if x == y or (math.isnan(x) and math.isnan(y)):
            if math.copysign(1, x) != math.copysign(1, y):
                n += 1  # a zero of the other sign
            continue
        n += 1
        d = abs(x - y)
        ma = max(ma, d)
        if x != 0.0:
            mr = max(mr, d / abs(x))
    return ma, mr, n


def compare_records(a, b):
    ha, ra = rows(os.path.join(a, "records.csv"))
    hb, rb = rows(os.path.join(b, "records.csv"))
    out = {"rows": [len(ra), len(rb)], "identical_bytes": open(os.path.join(a, "records.csv"), "rb").read()
           == open(os.path.join(b, "records.csv"), "rb").read(), "columns": {}}
    if ha != hb:
        out["header_differs"] = True
        return out
    for j, name in enumerate(ha):
        xa = [float(r[j]) for r in ra]
        xb = [float(r[j]) for r in rb]
        ma, mr, n = diff(xa, xb)
        out["columns"][name] = {"differing": n, "max_abs": ma, "max_rel": mr}
    return out


def compare_results(a, b):
    ja = json.load(open(os.path.join(a, "result.json")))
    jb = json.load(open(os.path.join(b, "result.json")))
    out = {}
    for k in ["dr_km", "dvr_m_s", "dvt_m_s", "dvn_m_s", "dphi_deg", "mass_final_kg", "max_pointing_err_deg_after_1h"]:
        if k in ja and k in jb:
            out[k] = {"a": ja[k], "b": jb[k], "abs": abs(ja[k] - jb[k]), "bit_identical": ja[k] == jb[k]}
    fa, fb = ja.get("final_polar", []), jb.get("final_polar", [])
    ma, mr, n = diff(fa, fb)
    out["final_polar"] = {"a": [x.hex() for x in fa], "b": [x.hex() for x in fb], "differing": n,
                          "max_abs": ma, "max_rel": mr}
    ta, tb = ja.get("max_torque_nm", []), jb.get("max_torque_nm", [])
    out["max_torque_nm"] = {"a": ta, "b": tb, "differing": diff(ta, tb)[2]}
    return out


def compare_torques(log_b, run_a, run_b):
    hl, rl = rows(log_b)
    got = {int(r[0]): [float(x) for x in r[2:5]] for r in rl}
    out = {"ticks": len(got)}
    for name, run in [("vs_run_a_records", run_a), ("vs_own_records", run_b)]:
        h, rr = rows(os.path.join(run, "records.csv"))
        i_t, i_m = h.index("t_s"), h.index("mx_nm")
        ref = {}
        for r in rr:
            ref[float(r[i_t])] = [float(x) for x in r[i_m:i_m + 3]]
        # Tick k of a 1-s run is at t = k; the logged t_s is the state's.
        t_of = {int(r[0]): float(r[1]) for r in rl}
        pairs = [(got[k], ref[t_of[k]]) for k in got if t_of[k] in ref]
        flat_a = [x for p in pairs for x in p[1]]
        flat_b = [x for p in pairs for x in p[0]]
        ma, mr, n = diff(flat_a, flat_b)
        out[name] = {"ticks_compared": len(pairs), "differing_values": n, "max_abs_nm": ma, "max_rel": mr}
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run_a")
    p.add_argument("run_b")
    p.add_argument("--torque-log", help="attitude_target.py's torque log of run B")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    rep = {"a": a.run_a, "b": a.run_b, "records": compare_records(a.run_a, a.run_b),
           "result": compare_results(a.run_a, a.run_b)}
    if a.torque_log:
        rep["torques"] = compare_torques(a.torque_log, a.run_a, a.run_b)
    r = rep["records"]
    print(f"records.csv: {r['rows'][0]} / {r['rows'][1]} rows, byte-identical: {r['identical_bytes']}")
    for name, c in r.get("columns", {}).items():
        if c["differing"]:
            print(f"  {name:>18}: {c['differing']} cells differ, max abs {c['max_abs']:.3e}, max rel {c['max_rel']:.3e}")
    res = rep["result"]
    for k, v in res.items():
        if k == "final_polar":
            print(f"final_polar: {v['differing']} of 6 differ (max abs {v['max_abs']:.3e}, max rel {v['max_rel']:.3e})")
        elif k == "max_torque_nm":
            print(f"max_torque_nm: {v['differing']} of 3 differ")
        else:
            print(f"{k}: {v['a']!r} / {v['b']!r}, |diff| {v['abs']:.3e}, bit-identical {v['bit_identical']}")
    if "torques" in rep:
        t = rep["torques"]
        for name in ["vs_run_a_records", "vs_own_records"]:
            c = t[name]
            print(f"torque log {name}: {c['ticks_compared']} ticks, {c['differing_values']} values differ, "
                  f"max abs {c['max_abs_nm']:.3e} N m, max rel {c['max_rel']:.3e}")
    if a.json:
        print(json.dumps(rep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
