"""GIWC and balance-potential timings, side by side, plus the fast route's gap.

Run: ``python benchmarks/bench_giwc.py [--quick] [--naive-timeout S]``.

Stances (TALOS-like: 90 kg, soles 0.21 × 0.13 m, μ = 0.7, feet f_min = 50 N):

* 2 feet parallel, 0.2 m apart; 2 feet toe-out (yaw ±0.2 rad);
* 2 feet + a hand on a wall (f_min 10 N, f_max 100 N);
* 4 contacts: 2 feet + the wall hand + a hand on a table (f_min 10, f_max 150 N).

Columns: the controller's ``fast`` GIWC against the exact routes measured in the
same run — ``exact`` (the library's robust route: qhull-pruned vertex sums united
with cdd's Cayley-embedding facets, every row verified) and the naive route (all sums
of the contacts' vertices + cdd, run in a child process, stopped after a timeout;
cdd alone may also miss facets).
The gap of the conservative fast GIWC: the largest and mean depth of its faces
inside the exact set (support function of the exact sum minus the fast offset, in
normalized units [N]), and the share of LP-feasible random wrenches it rejects.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.timing import ms_row, text_row  # noqa: E402
from server.polyhedra.hrep_conversion import minkowski_sum_hrep  # noqa: E402
from server.stability.balance_potential import BalancePotential, InteractionWrench  # noqa: E402
from server.stability.contact_model import Contact  # noqa: E402
from server.stability.giwc import Giwc, compute_giwc  # noqa: E402
from server.stability.support_areas import static_com_polygon  # noqa: E402

MASS = 90.0
SOLE = (0.105, 0.065)


def feet(yaw: float = 0.0) -> list[Contact]:
    def rz(a: float) -> np.ndarray:
        return Rotation.from_euler("z", a).as_matrix()

    return [
        Contact("lf", [0.0, 0.1, 0.0], rz(yaw), SOLE, 0.7, 50.0),
        Contact("rf", [0.0, -0.1, 0.0], rz(-yaw), SOLE, 0.7, 50.0),
    ]


def wall_hand() -> Contact:
    wall = Rotation.from_euler("y", -math.pi / 2).as_matrix()  # normal −x
    return Contact("rh", [0.45, -0.3, 1.0], wall, (0.04, 0.04), 0.7, 10.0, 100.0)


def table_hand() -> Contact:
    return Contact("lh", [0.4, 0.3, 0.8], np.eye(3), (0.05, 0.04), 0.6, 10.0, 150.0)


STANCES: dict[str, Callable[[], list[Contact]]] = {
    "2 feet parallel": feet,
    "2 feet toe-out": lambda: feet(0.2),
    "2 feet + wall hand": lambda: [*feet(), wall_hand()],
    "4 contacts": lambda: [*feet(), wall_hand(), table_hand()],
}
BUDGET_MS = {
    "2 feet parallel": 5.0,
    "2 feet toe-out": 5.0,
    "2 feet + wall hand": 20.0,
    "4 contacts": 100.0,
}


def median_s(fn: Callable[[], object], repeat: int, warmup: int = 2) -> float:
    """Median wall time of one call [s] over ``repeat`` calls (slow functions)."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return float(np.median(samples))


def median_fast_s(fn: Callable[[], object], calls: int) -> float:
    """Median over batches of the mean time of one call [s] (µs-scale functions).

    Batches of 200 calls keep the timer's own cost out; 0.2 s of warm-up lets the
    CPU leave its idle clock first.
    """
    end = time.perf_counter() + 0.2
    while time.perf_counter() < end:
        fn()
    batch = 200
    samples = []
    for _ in range(max(5, calls // batch)):
        start = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - start) / batch)
    return float(np.median(samples))


def _naive_child(summands: tuple, queue: mp.Queue) -> None:  # type: ignore[type-arg]
    start = time.perf_counter()
    try:
        faces = len(minkowski_sum_hrep(summands, method="naive"))
        queue.put((time.perf_counter() - start, faces, ""))
    except Exception as exc:  # report, do not crash the benchmark
        queue.put((time.perf_counter() - start, -1, type(exc).__name__))


def naive_exact(giwc: Giwc, timeout: float) -> tuple[float | None, str]:
    """Seconds of the naive route (None if stopped at the timeout) and a note."""
    points = math.prod(len(v.points) for v in giwc.summands)
    ctx = mp.get_context("fork")
    queue: mp.Queue = ctx.Queue()  # type: ignore[type-arg]
    proc = ctx.Process(target=_naive_child, args=(giwc.summands, queue))
    proc.start()
    proc.join(timeout)
    if proc.is_alive():
        proc.terminate()
        proc.join()
        return None, f"{points} candidate points, stopped after {timeout:.0f} s"
    seconds, faces, err = queue.get()
    note = f"{points} pts, {faces} faces" if not err else f"{points} pts, cdd {err}"
    return seconds, note


def lp_feasible(contacts: list[Contact], wrench_at_origin: np.ndarray) -> bool:
    """Per-contact wrenches in their sets (eq. 6) summing to the given wrench."""
    k = len(contacts)
    blocks = [c.hrep_local for c in contacts]
    a_ub = np.zeros((sum(len(b) for _, b in blocks), 6 * k))
    b_ub = np.zeros(len(a_ub))
    row = 0
    for i, (a, b) in enumerate(blocks):
        a_ub[row : row + len(b), 6 * i : 6 * i + 6] = a
        b_ub[row : row + len(b)] = b
        row += len(b)
    res = linprog(
        np.zeros(6 * k),
        A_ub=a_ub,
        b_ub=b_ub,
        A_eq=np.hstack([c.wrench_to_world() for c in contacts]),
        b_eq=wrench_at_origin,
        bounds=(None, None),
        method="highs",
    )
    return res.status == 0


def rejected_share(
    fast: Giwc, contacts: list[Contact], samples: int, rng: np.random.Generator
) -> tuple[float, int]:
    """Share of LP-feasible random wrenches outside the fast GIWC, and their count.

    Wrenches: the balancing wrench of a 90 kg robot standing at the stance centre,
    plus Gaussian noise of 150 N / 150 N·L per normalized component.
    """
    weight = MASS * 9.81
    ref = fast.reference_point
    centre = fast.normalize(
        np.r_[0.0, 0.0, weight, weight * ref[1], -weight * ref[0], 0.0]
    )
    n_inv = np.linalg.inv(fast.normalization)
    feasible = rejected = 0
    for _ in range(samples):
        w = n_inv @ (centre + rng.normal(0.0, 150.0, 6))
        if lp_feasible(contacts, w):
            feasible += 1
            rejected += not fast.contains(w)
    return (rejected / feasible if feasible else math.nan), feasible


def naive_potential(giwc: Giwc, mass: float, w_int: np.ndarray):  # type: ignore[no-untyped-def]
    """eq. (11)-(14) transcribed directly in numpy, nothing precomputed."""
    a, b, n_mat = giwc.A, giwc.b, giwc.normalization
    weight = mass * 9.81
    dw_dc = n_mat @ np.array(
        [[0, 0], [0, 0], [0, 0], [0, weight], [-weight, 0], [0, 0]], dtype=float
    )

    def evaluate(c: np.ndarray) -> tuple[float, np.ndarray]:
        w_bal = -w_int + np.array([0, 0, weight, weight * c[1], -weight * c[0], 0])
        norms = np.linalg.norm(a, axis=1)
        d = (b - a @ (n_mat @ w_bal)) / norms  # eq. (11)
        grad = (a / (d**2 * norms)[:, None]).sum(axis=0) @ dw_dc  # eq. (14)
        return float(np.sum(1.0 / d)), grad  # eq. (13)

    return evaluate


def giwc_rows(stances: Sequence[str], naive_timeout: float, reps: int = 5) -> list[str]:
    """Rows of the one ``make bench`` table (:data:`TABLE_HEADER` columns): per
    stance, the controller's fast GIWC, the project's exact (robust) route and the
    naive exact route, all in this run."""
    rows = []
    for name in stances:
        contacts = STANCES[name]()
        compute_giwc(contacts, "fast")  # warm-up
        fast_ms = [
            1e3 * median_s(lambda c=contacts: compute_giwc(c, "fast"), 1, 0)
            for _ in range(reps)
        ]
        fast = compute_giwc(contacts, "fast")
        exact_reps = 3 if len(contacts) <= 2 else 1
        exact_ms = [
            1e3 * median_s(lambda c=contacts: compute_giwc(c, "exact"), 1, 0)
            for _ in range(exact_reps)
        ]
        exact = compute_giwc(contacts, "exact")
        t_naive, note = naive_exact(exact, naive_timeout)
        rows += [
            ms_row(
                f"GIWC fast (controller's route), {name}",
                fast_ms,
                f"{fast.num_faces} faces, conservative; {len(fast_ms)} runs",
            ),
            ms_row(
                f"GIWC exact (project's robust route), {name}",
                exact_ms,
                f"{exact.num_faces} faces; {len(exact_ms)} run(s)",
            ),
            text_row(
                f"GIWC naive exact (all vertex sums + cdd), {name}",
                f"{1e3 * t_naive:.0f} ms" if t_naive is not None else "> timeout",
                "",
                f"1 run; {note}",
            ),
        ]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--naive-timeout", type=float, default=30.0, help="[s]")
    args = parser.parse_args()
    reps = 5 if args.quick else 20
    lp_samples = 150 if args.quick else 500
    rng = np.random.default_rng(0)

    load = os.getloadavg()[0]
    print(f"(load average at start: {load:.2f} on {os.cpu_count()} cores)\n")
    print("## GIWC construction (medians, same run)\n")
    print(
        "| stance | fast [ms] | budget [ms] | faces fast | exact [ms] "
        "| faces exact | naive exact [ms] | naive/fast | note |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    gaps = []
    fast_giwcs: dict[str, Giwc] = {}
    for name, make in STANCES.items():
        contacts = make()
        t_fast = median_s(lambda c=contacts: compute_giwc(c, "fast"), reps)
        fast = compute_giwc(contacts, "fast")
        fast_giwcs[name] = fast
        exact_reps = 3 if len(contacts) <= 2 else 1
        t_exact = median_s(
            lambda c=contacts: compute_giwc(c, "exact"), exact_reps, warmup=0
        )
        exact = compute_giwc(contacts, "exact")
        t_naive, note = naive_exact(exact, args.naive_timeout)
        naive_ms = f"{1e3 * t_naive:.1f}" if t_naive is not None else "> timeout"
        ratio = f"{t_naive / t_fast:.0f}×" if t_naive is not None else "—"
        print(
            f"| {name} | {1e3 * t_fast:.2f} | {BUDGET_MS[name]:.0f} | {fast.num_faces} "
            f"| {1e3 * t_exact:.1f} | {exact.num_faces} | {naive_ms} | {ratio} "
            f"| {note} |"
        )
        gap = fast.face_gap()
        share, n_feasible = rejected_share(fast, contacts, lp_samples, rng)
        gaps.append((name, gap, share, n_feasible, fast, exact))

    print("\n## Conservative gap of the fast GIWC (inner approximation)\n")
    print(
        "| stance | min face depth [N] | max face depth [N] | mean [N] "
        "| LP-feasible rejected | static CoM area fast/exact |"
    )
    print("|---|---:|---:|---:|---:|---:|")

    def area(poly: np.ndarray) -> float:
        x, y = poly[:, 0], poly[:, 1]
        return 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))

    for name, gap, share, n_feasible, fast, exact in gaps:
        ratio = area(static_com_polygon(BalancePotential(fast, MASS))) / area(
            static_com_polygon(BalancePotential(exact, MASS))
        )
        print(
            f"| {name} | {gap.min():.2f} | {gap.max():.2f} | {gap.mean():.2f} "
            f"| {100 * share:.1f} % of {n_feasible} | {ratio:.3f} |"
        )

    print("\n## Potential (per controller tick)\n")
    print("| what | faces | ours [µs] | reference [µs] | ratio | reference is |")
    print("|---|---:|---:|---:|---:|---|")
    big = fast_giwcs["4 contacts"]
    sub = Giwc(
        A=big.A[:200],
        b=big.b[:200],
        reference_point=big.reference_point,
        characteristic_length=big.characteristic_length,
        method="fast",
        contact_names=big.contact_names,
        summands=big.summands,
    )
    inter = [
        InteractionWrench((0.35, 0.2, 1.0), (-40.0, 5.0, -30.0)),
        InteractionWrench((0.35, -0.2, 1.0), (-40.0, -5.0, -30.0)),
    ]
    n_eval = 2000 if args.quick else 20000
    c = np.array([0.01, -0.02])
    for label, giwc in [("200 faces", sub), *fast_giwcs.items()]:
        pot = BalancePotential(giwc, MASS, inter)
        t_ours = median_fast_s(lambda p=pot: p.evaluate(c), n_eval)
        naive = naive_potential(giwc, MASS, pot.interaction_wrench_at_origin)
        t_ref = median_fast_s(lambda f=naive: f(c), n_eval // 4)
        print(
            f"| H + ∇H, {label} | {giwc.num_faces} | {1e6 * t_ours:.1f} "
            f"| {1e6 * t_ref:.1f} | {t_ref / t_ours:.0f}× | eq. (11)-(14) as printed |"
        )
    pot = BalancePotential(sub, MASS, inter)
    t_upd = median_fast_s(lambda: pot.update_interaction(inter), n_eval)
    t_new = median_s(lambda: BalancePotential(sub, MASS, inter), 200, warmup=5)
    print(
        f"| update_interaction (2 wrenches) | 200 | {1e6 * t_upd:.1f} "
        f"| {1e6 * t_new:.1f} | {t_new / t_upd:.0f}× | new BalancePotential |"
    )
    full = BalancePotential(fast_giwcs["2 feet + wall hand"], MASS, inter)
    t_arg = median_s(full.argmin, 20 if args.quick else 100)
    opt = full.argmin()
    t_warm = median_s(lambda: full.argmin(opt.com_xy), 20 if args.quick else 100)
    print(
        f"| argmin H, 2 feet + wall hand | {full.giwc.num_faces} | {1e6 * t_warm:.0f} "
        f"| {1e6 * t_arg:.0f} | {t_arg / t_warm:.1f}× | cold start (Chebyshev LP) |"
    )
    print(
        f"\nargmin: {opt.iterations} Newton steps, x = {opt.com_xy.round(4).tolist()} m"
    )


if __name__ == "__main__":
    main()
