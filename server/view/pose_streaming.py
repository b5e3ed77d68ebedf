"""Streaming poses to viser: poses relative to the parent node, and fast writes.

viser composes a node's pose with its parents', so each node carries its pose in
its parent node (:func:`relative_poses`): across a hinge the relative position is
constant and a moving link costs one orientation message per frame.
:class:`PoseWriter` queues those messages without viser's slow public setters.
"""

from __future__ import annotations

import logging

import numpy as np
import numpy.typing as npt
import viser

from server.core.types import FloatArray

log = logging.getLogger(__name__)


def quat_multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    """(n, 4) Hamilton products a ⊗ b of w-x-y-z quaternions (n, 4)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def relative_poses(
    xpos: FloatArray,
    xquat: FloatArray,
    bodies: npt.NDArray[np.intp],
    parents: npt.NDArray[np.intp],
) -> tuple[FloatArray, FloatArray]:
    """Poses of ``bodies`` in their ``parents`` (0 = world) from world poses.

    p_rel = R_pᵀ (p_c − p_p), q_rel = q̄_p ⊗ q_c; (n, 3) and (n, 4), w-x-y-z.
    """
    qp = xquat[parents].copy()
    qp[:, 1:] *= -1.0  # conjugate
    d = xpos[bodies] - xpos[parents]
    u, w = qp[:, 1:], qp[:, :1]
    t = 2.0 * np.cross(u, d)
    p_rel = d + w * t + np.cross(u, t)
    q_rel = quat_multiply(qp, xquat[bodies])
    return p_rel, q_rel


class PoseWriter:
    """Writes body poses to viser mesh handles, fast.

    viser's public ``position`` / ``wxyz`` setters cost ≈ 60 µs each (a cast and
    an ``np.allclose`` against the old value); with ~50 moving bodies at 40 Hz that
    is a fifth of a core. The caller already sends only bodies that moved, so this
    queues viser's own pose messages directly (≈ 14 µs) and keeps the handle's
    state in step. If a viser release changes those internals, it falls back to
    the public setters.
    """

    def __init__(self) -> None:
        try:
            from viser import _messages

            self._position_message = _messages.SetPositionMessage
            self._orientation_message = _messages.SetOrientationMessage
            self.fast = True
        except (ImportError, AttributeError):
            self.fast = False

    def write(
        self,
        handle: viser.SceneNodeHandle,
        position: FloatArray | None,
        wxyz: FloatArray | None,
    ) -> None:
        """Set the handle's position and/or orientation (None: leave it)."""
        if self.fast:
            try:
                impl = handle._impl
                queue = impl.api._queue_scene_message
                if position is not None:
                    p = (float(position[0]), float(position[1]), float(position[2]))
                    impl.position[:] = p
                    queue(self._position_message(impl.name, p))
                if wxyz is not None:
                    q = tuple(float(x) for x in wxyz)
                    impl.wxyz[:] = q
                    queue(self._orientation_message(impl.name, q))
                return
            except (AttributeError, TypeError):
                log.warning("viser internals changed: using its public pose setters")
                self.fast = False
        if position is not None:
            handle.position = position
        if wxyz is not None:
            handle.wxyz = wxyz


def resend_label_positions(
    server: viser.ViserServer, labels: list[viser.LabelHandle]
) -> None:
    """Send each viewer the positions of ``labels`` again.

    viser's client (1.1.1) does not draw labels that existed before it joined
    (the GIWC slice title, the floor-map title, the slice axes) until their pose
    changes, and a page in software WebGL takes many seconds before it would
    accept such a message; the scene view calls this every few seconds. A
    visibility toggle does not help, and a broadcast of an unchanged value is
    dropped, hence one message per viewer and label (≈ 10 small messages).
    """
    try:
        from viser import _messages

        positions = [(h.name, tuple(float(x) for x in h.position)) for h in labels]
        for client in server.get_clients().values():
            queue = client.scene._websock_interface.queue_message
            for name, position in positions:
                queue(_messages.SetPositionMessage(name, position))
    except AttributeError:  # other viser internals: labels may stay hidden
        log.debug("cannot resend labels with this viser version")
