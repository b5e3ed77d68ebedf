"""Objects held by someone or carried by the hands: MuJoCo welds switched at run time.

Experiment 1 of the paper hands a box to the robot and takes it back; the controller
knows nothing of it. Here every movable scene object has one weld per possible holder
(``world`` — a person holding it still — and each hand end-effector), all built
inactive by :func:`server.robot.model_loading.build_mujoco_spec`. Attaching an object to
a set of holders turns their welds on **at the current relative pose** (so nothing
jumps) and the others off; attaching it to nobody releases it to fall.

Weld data layout (MuJoCo ``eq_data`` for a body weld): anchor (3), relpose position
(3) and quaternion (4) of body2 in body1's frame, torque scale (1). Body1 is the
holder, body2 the object.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import mujoco
import numpy as np

from server.core.errors import CommandError
from server.robot.model_loading import SceneObject, weld_name

WORLD = "world"


class ObjectAttachments:
    """Which holders each movable object is welded to; changes the welds."""

    def __init__(
        self,
        model: mujoco.MjModel,
        objects: Iterable[SceneObject],
        hands: Sequence[str],
    ) -> None:
        self.model = model
        self.holders = (WORLD, *hands)
        self.initial: dict[str, tuple[str, ...]] = {}
        self._welds: dict[str, dict[str, int]] = {}
        for obj in objects:
            if obj.fixed:
                continue
            self.initial[obj.name] = tuple(obj.attached_to)
            self._welds[obj.name] = {
                holder: model.eq(weld_name(obj.name, holder)).id
                for holder in self.holders
            }
        self.state: dict[str, tuple[str, ...]] = {}

    def reset(self, data: mujoco.MjData) -> None:
        """The start attachments of the scene (after ``mj_resetData``)."""
        self.state = {name: () for name in self._welds}
        for name, holders in self.initial.items():
            self.attach(data, name, holders)

    def validate(self, name: object, holders: object) -> tuple[str, tuple[str, ...]]:
        """(object, holders) if valid, else a CommandError naming what is."""
        if name not in self._welds:
            raise CommandError(
                f"Unknown movable object {name!r}; valid: "
                f"{', '.join(self._welds) or 'none in this scene'}"
            )
        if isinstance(holders, str) or not isinstance(holders, Sequence):
            raise CommandError(
                f"holders must be a list of names from {list(self.holders)}"
            )
        bad = [h for h in holders if h not in self.holders]
        if bad or len(set(holders)) != len(holders):
            raise CommandError(
                f"holders {list(holders)!r} must be distinct names from "
                f"{list(self.holders)}"
            )
        return str(name), tuple(holders)

    def attach(self, data: mujoco.MjData, name: str, holders: Sequence[str]) -> None:
        """Weld ``name`` to exactly ``holders`` at the current pose ([] releases)."""
        name, holders = self.validate(name, holders)
        m = self.model
        mujoco.mj_kinematics(m, data)  # poses of the current qpos
        for holder, eq in self._welds[name].items():
            on = holder in holders
            if on:
                b1, b2 = m.eq_obj1id[eq], m.eq_obj2id[eq]
                r1 = data.xmat[b1].reshape(3, 3)
                inverse = np.zeros(4)
                relquat = np.zeros(4)
                mujoco.mju_negQuat(inverse, data.xquat[b1])
                mujoco.mju_mulQuat(relquat, inverse, data.xquat[b2])
                m.eq_data[eq, 0:3] = 0.0
                m.eq_data[eq, 3:6] = r1.T @ (data.xpos[b2] - data.xpos[b1])
                m.eq_data[eq, 6:10] = relquat
                m.eq_data[eq, 10] = 1.0
            data.eq_active[eq] = 1 if on else 0
        self.state[name] = holders
