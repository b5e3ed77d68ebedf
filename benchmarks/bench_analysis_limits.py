"""The cost of ``POST /api/analysis/equilibrium`` per number of contacts: the
measurements its limits (server/api/analysis.py) were chosen from.

    python -m benchmarks bench_analysis_limits [--max-contacts 8] [--cap-seconds 150]

For n = 1..8 contacts (rectangles around a circle, each yawed), without force
caps and with ``max_normal_force`` on every contact: the CPU time of the exact LP,
the GIWC (fast route), H and the polygon — each case in a process of its own,
stopped after ``--cap-seconds``. The limits are not applied here (the analysis
function is called directly).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from typing import Any

from benchmarks.lab_process import ROOT


def stance(n: int, capped: bool) -> dict[str, Any]:
    contacts = []
    for i in range(n):
        a = 2 * math.pi * i / n
        r = 0.15 + 0.05 * (i % 2)
        yaw = 0.3 * i + 0.1
        c, s = math.cos(yaw), math.sin(yaw)
        contacts.append(
            {
                "name": f"c{i}",
                "position": [r * math.cos(a), r * math.sin(a), 0.0],
                "rotation": [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
                "half_extents": [0.1, 0.06],
                "friction": 0.7,
                "max_normal_force": 600.0 if capped else None,
            }
        )
    return {"contacts": contacts, "mass": 90.0, "com": [0.0, 0.0, 0.9]}


def one_case(n: int, capped: bool) -> dict[str, Any]:
    """Time the parts of one analysis (in this process) [CPU s]."""
    import numpy as np

    from server.api.analysis import ContactIn, EquilibriumRequest, _contacts
    from server.stability.balance_potential import (
        BalancePotential,
        interaction_wrench_at_origin,
    )
    from server.stability.equilibrium_lp import static_equilibrium_lp
    from server.stability.giwc import compute_giwc
    from server.stability.support_areas import static_com_polygon

    data = stance(n, capped)
    # each contact validated; the request built past its limits on purpose
    request = EquilibriumRequest.model_construct(
        contacts=[ContactIn.model_validate(c) for c in data["contacts"]],
        mass=data["mass"],
        com=tuple(data["com"]),
        interaction_wrenches=[],
        method="fast",
    )
    out: dict[str, Any] = {"contacts": n, "capped": capped}
    t0 = time.process_time()
    contacts = _contacts(request)
    w = interaction_wrench_at_origin([])
    com = np.array(request.com)
    static_equilibrium_lp(contacts, request.mass, com, w)
    out["lp_s"] = time.process_time() - t0
    t0 = time.process_time()
    giwc = compute_giwc(contacts, "fast")
    out["giwc_s"] = time.process_time() - t0
    t0 = time.process_time()
    pot = BalancePotential(giwc, request.mass)
    pot.update_interaction_wrench_at_origin(w)
    pot.evaluate(com[:2])
    pot.argmin()
    static_com_polygon(pot)
    out["potential_s"] = time.process_time() - t0
    out["faces"] = giwc.num_faces
    out["total_s"] = out["lp_s"] + out["giwc_s"] + out["potential_s"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_analysis_limits")
    parser.add_argument("--max-contacts", type=int, default=8)
    parser.add_argument("--cap-seconds", type=float, default=150.0)
    parser.add_argument(
        "--case", nargs=2, metavar=("N", "CAPPED"), help=argparse.SUPPRESS
    )
    args = parser.parse_args(sys.argv[1:])
    if args.case:
        print(json.dumps(one_case(int(args.case[0]), args.case[1] == "1")))
        return
    print("| contacts | LP | whole analysis, no caps | whole analysis, all capped |")
    print("|---:|---:|---:|---:|")
    for n in range(1, args.max_contacts + 1):
        cells = []
        for capped in (False, True):
            try:
                done = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "benchmarks",
                        "bench_analysis_limits",
                        "--case",
                        str(n),
                        "1" if capped else "0",
                    ],
                    cwd=ROOT,
                    capture_output=True,
                    text=True,
                    timeout=args.cap_seconds,
                    check=True,
                )
                cells.append(json.loads(done.stdout.strip().splitlines()[-1]))
            except subprocess.TimeoutExpired:
                cells.append(None)
        lp = cells[0]["lp_s"] * 1e3 if cells[0] else float("nan")
        shown = [
            f"{c['total_s']:.2f} s ({c['faces']} faces)"
            if c
            else f"> {args.cap_seconds:g} s"
            for c in cells
        ]
        print(f"| {n} | {lp:.0f} ms | {shown[0]} | {shown[1]} |", flush=True)


if __name__ == "__main__":
    main()
