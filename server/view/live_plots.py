"""Live plots in the GUI: short rolling windows (uPlot through viser).

viser's ``add_uplot`` resends the whole arrays on every update, so the windows are
short (:data:`WINDOW` seconds sampled at :data:`SAMPLE_HZ`) and pushed at
:data:`PUSH_HZ`. Plotted, like the paper's figures 5–7: H (and one line per
candidate contact configuration once the controller reports
``candidate_potentials``), CoM x/y, measured ZMP x/y, and the force on each hand
(the commanded interaction force F_int on the robot, what the paper plots).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import viser
import viser.uplot as uplot

from server.view.overlays.frame import Frame

WINDOW = 10.0
"""Plotted time span [s of simulated time]."""
SAMPLE_HZ = 5.0
"""Samples per second of wall time (at most): 50 points per line."""
PUSH_HZ = 4.0
"""Plot refreshes per second."""
H_INF_RATIO = 10.0
"""H = ∞ (CoM outside the feasible region) is drawn at this multiple of the
largest finite H in the window (the H plot has a log scale)."""
REFRESH = 2.0
"""A plot is resent at least this often [s], changed or not: a plot that a
browser mounts while the simulation is paused draws on its next update."""


def short_label(end_effector: str) -> str:
    """``left_foot`` -> "LF": the initials, for the H plot's legend."""
    return "".join(part[:1].upper() for part in end_effector.split("_"))


PALETTE = (
    "#1f6feb",
    "#cf222e",
    "#2da44e",
    "#8250df",
    "#fb8500",
    "#0a7e6e",
    "#bf3989",
    "#6e7781",
    "#9a6700",
)


@dataclass(frozen=True)
class PlotSpec:
    key: str
    title: str
    labels: tuple[str, ...]


class RollingSeries:
    """Time plus named channels over the last :data:`WINDOW` seconds."""

    def __init__(self, labels: Sequence[str], window: float = WINDOW) -> None:
        self.labels = tuple(labels)
        self.window = window
        self.t: deque[float] = deque()
        self.values: dict[str, deque[float]] = {k: deque() for k in self.labels}
        self.version = 0
        """Bumped by every change (the plot is resent only when it changed)."""

    def append(self, t: float, values: dict[str, float]) -> None:
        """Add a sample at time ``t`` [s]; none while time stands still (paused)."""
        if self.t and t < self.t[-1]:  # simulation reset: start over
            self.clear()
        if self.t and t == self.t[-1]:
            return
        self.version += 1
        self.t.append(t)
        for k in self.labels:
            self.values[k].append(float(values.get(k, math.nan)))
        while self.t and self.t[0] < t - self.window:
            self.t.popleft()
            for k in self.labels:
                self.values[k].popleft()

    def clear(self) -> None:
        self.version += 1
        self.t.clear()
        for q in self.values.values():
            q.clear()

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(t, channel…) as float64 arrays; NaN replaced by the previous value
        (±inf kept)."""
        out = [np.array(self.t, dtype=np.float64)]
        for k in self.labels:
            arr = np.array(self.values[k], dtype=np.float64)
            if arr.size and np.isnan(arr).any():
                arr = _fill_gaps(arr)
            out.append(arr)
        return tuple(out)


def _fill_gaps(arr: np.ndarray) -> np.ndarray:
    """NaN entries (no sample) take the previous value (0 before the first)."""
    out = arr.copy()
    last = 0.0
    for i, x in enumerate(out):
        if math.isnan(x):
            out[i] = last
        else:
            last = x
    return out


def _label(configuration: str) -> str:
    """Legend label of a candidate configuration: ``left_foot+right_hand`` -> ``H
    LF+RH``."""
    parts = configuration.split("+")
    return "H " + "+".join(short_label(p) for p in parts)


def _as_float(value: object) -> float:
    """A sample value; None (JSON's ∞) and non-numbers become +inf / NaN."""
    if value is None:
        return math.inf
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def _infinite_drawn_high(lines: Sequence[np.ndarray]) -> list[np.ndarray]:
    """+inf replaced by :data:`H_INF_RATIO` × the largest finite value of all lines;
    values ≤ 0 (impossible for H) by the smallest positive one (log scale)."""
    finite = np.concatenate([x[np.isfinite(x) & (x > 0)] for x in lines])
    high = H_INF_RATIO * float(finite.max()) if finite.size else 1.0
    low = float(finite.min()) if finite.size else 1.0
    out = []
    for x in lines:
        y = np.where(np.isposinf(x), high, x)
        out.append(np.where(np.isfinite(y) & (y > 0), y, low))
    return out


def _series(
    labels: Sequence[str], emphasize_first: bool = False
) -> tuple[uplot.Series, ...]:
    return (
        uplot.Series(label="t [s]"),
        *(
            uplot.Series(
                label=name,
                stroke=PALETTE[i % len(PALETTE)],
                width=3 if emphasize_first and i == 0 else 2,  # the active H
            )
            for i, name in enumerate(labels)
        ),
    )


class LivePlots:
    """Rolling buffers and their uPlot handles."""

    def __init__(self, server: viser.ViserServer, hands: Sequence[str] = ()) -> None:
        self.server = server
        self.hands = tuple(hands)
        """The robot's hands (from its config): one force plot each."""
        self._folder: viser.GuiFolderHandle | None = None
        self._handles: dict[str, viser.GuiUplotHandle] = {}
        self._buffers: dict[str, RollingSeries] = {}
        self._titles: dict[str, str] = {}
        self._candidates: tuple[str, ...] = ()
        self._pushed: dict[str, tuple[int, float]] = {}
        self._ranges: dict[str, dict] = {}
        """Plot key -> the scales last sent (resent only when they change)."""
        """Plot key -> (buffer version, time.monotonic()) last sent."""
        self.pushes = 0

    def build_gui(self) -> None:
        """The plots, in the current GUI container."""
        specs = (
            PlotSpec("h", "Balance potential H [1/N], log scale", ("H",)),
            PlotSpec("com", "CoM position [m]", ("x", "y")),
            PlotSpec("zmp", "Measured ZMP [m]", ("x", "y")),
            *(
                PlotSpec(h, f"Force on the {h.replace('_', ' ')} [N]", ("x", "y", "z"))
                for h in self.hands
            ),
        )
        for spec in specs:
            self._add_plot(spec.key, spec.title, spec.labels)
        self.server.gui.add_markdown(
            "<small>Last 10 s. H: the active configuration and, when the "
            "controller reports them, every candidate (LF/RF/LH/RH = left/right "
            "foot/hand); ∞ (CoM outside the feasible region) is drawn at 10× the "
            "largest finite value. Hand forces: the interaction force F_int the "
            "controller commands (on the robot).</small>"
        )

    def _add_plot(
        self, key: str, title: str, labels: Sequence[str], order: float | None = None
    ) -> None:
        buffer = RollingSeries(labels)
        self._buffers[key] = buffer
        self._pushed.pop(key, None)
        self._titles[key] = title
        scales = {"x": uplot.Scale(time=False, auto=True)}
        if key == "h":
            scales["y"] = uplot.Scale(distr=3)  # log: H spans decades across stances
        self._handles[key] = self.server.gui.add_uplot(
            data=tuple(np.ones(1) for _ in range(len(labels) + 1)),
            series=_series(labels, emphasize_first=key == "h"),
            title=title,
            scales=scales,
            legend=uplot.Legend(show=True),
            height=150,
            order=order,
        )

    def clear(self) -> None:
        for buffer in self._buffers.values():
            buffer.clear()
        self._ranges.clear()

    def sample(self, frame: Frame, candidates: dict[str, float] | None = None) -> None:
        """Append one sample of ``frame`` (and candidate potentials, name -> H)."""
        if not self._buffers:
            return
        t = frame.time
        values = {"H": _as_float(frame.potential)}
        if candidates:
            names = tuple(sorted(candidates))
            if names != self._candidates:
                self._rebuild_h_plot(names)
            values.update({_label(n): _as_float(v) for n, v in candidates.items()})
        self._buffers["h"].append(t, values)
        self._buffers["com"].append(t, {"x": frame.com[0], "y": frame.com[1]})
        zmp = frame.zmp_measured
        self._buffers["zmp"].append(
            t, {"x": zmp[0], "y": zmp[1]} if zmp is not None else {}
        )
        for hand in self.hands:
            f = frame.hand_force_by_name.get(hand)
            self._buffers[hand].append(
                t, {"x": f[0], "y": f[1], "z": f[2]} if f is not None else {}
            )

    def _rebuild_h_plot(self, names: tuple[str, ...]) -> None:
        """A new set of candidate configurations: one line each (re-created plot)."""
        self._candidates = names
        old = self._handles.pop("h")
        order = old.order
        old.remove()
        labels = ("H", *(_label(n) for n in names))
        with self._folder_context():
            self._add_plot("h", self._titles["h"], labels, order=order)

    def _folder_context(self) -> viser.GuiFolderHandle:
        assert self._folder is not None, "set_container() before candidate lines"
        return self._folder

    def set_container(self, folder: viser.GuiFolderHandle) -> None:
        """The container the plots live in (to re-create the H plot inside it)."""
        self._folder = folder

    def push(self) -> None:
        """Send the windows to the browsers (whole arrays; keep them short)."""
        now = time.monotonic()
        for key, handle in self._handles.items():
            buffer = self._buffers[key]
            version, sent_at = self._pushed.get(key, (-1, -math.inf))
            if version == buffer.version and now - sent_at < REFRESH:
                continue  # unchanged (e.g. paused): viser would resend it anyway
            data = buffer.arrays()
            if len(data[0]) < 2:
                continue
            if key == "h":
                data = (data[0], *_infinite_drawn_high(data[1:]))
            # viser's client keeps the scales of the first data it drew (uPlot's
            # resetScales is off) and stored relative x bounds that a reset
            # corrupts: the curves were drawn off the axes. Explicit ranges per
            # window, changed in steps, make every push land on its axes.
            scales = axis_ranges(data, log_y=key == "h")
            if scales != self._ranges.get(key):
                handle.scales = scales
                self._ranges[key] = scales
            handle.data = data
            self._pushed[key] = (buffer.version, now)
        self.pushes += 1


X_STEP = 0.5
"""The x range moves in steps of this [s] (each change redraws the plot)."""


def axis_ranges(data: tuple, log_y: bool = False) -> dict[str, uplot.Scale]:
    """Explicit x and y ranges for a plot's arrays (x first): the last WINDOW
    seconds, and the finite values padded by 10 %, rounded outwards so small
    changes keep the same ranges (on a log axis: whole decades)."""
    t = np.asarray(data[0], dtype=float)
    x_max = math.ceil(float(t[-1]) / X_STEP) * X_STEP
    x_min = min(float(t[0]), x_max - WINDOW)
    values = np.concatenate([np.asarray(d, dtype=float) for d in data[1:]])
    values = values[np.isfinite(values)]
    if log_y:
        values = values[values > 0]
        if not len(values):
            lo, hi = 1e-3, 1.0
        else:
            lo = 10.0 ** math.floor(math.log10(float(values.min())))
            hi = 10.0 ** math.ceil(math.log10(float(values.max())))
            hi = hi if hi > lo else lo * 10.0
        y = uplot.Scale(distr=3, auto=False, range=(lo, hi))
    else:
        if not len(values):
            lo, hi = -1.0, 1.0
        else:
            lo, hi = float(values.min()), float(values.max())
            pad = max(0.1 * (hi - lo), 1e-3 * max(abs(lo), abs(hi)), 1e-6)
            step = 10.0 ** math.floor(math.log10(hi - lo + 2 * pad))
            lo = math.floor((lo - pad) / step) * step
            hi = math.ceil((hi + pad) / step) * step
        y = uplot.Scale(auto=False, range=(lo, hi))
    return {"x": uplot.Scale(time=False, auto=False, range=(x_min, x_max)), "y": y}
