"""Where a declaration's state table sits in a compiled MuJoCo model, by named access.

Each coordinate's joint holds it in ``qpos`` and its rate in ``qvel`` (or a chain of
joints whose values add up to it: the absolute angle of a body hinged on another that
turns); each actuator state is its actuator's ``act``. A mechanism whose MJCF has joints
the engine does not (a hinge closing the loop, a ball's spin) maps a reported state to
MuJoCo's itself (:attr:`~harness.mechanisms.base.PlantSpec.mujoco_state`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Mechanism, ModelError

__all__ = ["StateMap", "addresses", "ids_of"]


def ids_of(model, kind, names, what: str, mechanism: Mechanism) -> np.ndarray:
    """MuJoCo ids of the objects `names` of `kind` (ModelError naming a missing one)."""
    import mujoco
    out = []
    for name in names:
        i = mujoco.mj_name2id(model, kind, name or "")
        if i < 0:
            raise ModelError(f"{mechanism.name}: the MJCF has no {what} {name!r}",
                             argument="mechanism")
        out.append(i)
    return np.array(out, dtype=int)


@dataclass(frozen=True)
class StateMap:
    """Where the reported state sits in MuJoCo's ``qpos``, ``qvel`` and ``act``.

    Each coordinate is its joint's value, or the sum of a chain of joints' values (the
    absolute angle of a body hinged on another that turns: link 2 on link 1 of the
    five-bar is theta2 = theta1 + elbow_B); its rate likewise in ``qvel``. ``chain``
    (coordinates x joints, 0/1) is None when every coordinate is one joint of its own,
    in order; a chain must be invertible (as many joints as coordinates)."""

    qadr: np.ndarray
    vadr: np.ndarray
    aadr: np.ndarray
    chain: np.ndarray | None = None

    def read(self, qpos, qvel, act) -> np.ndarray:
        q, v = np.asarray(qpos)[:, self.qadr], np.asarray(qvel)[:, self.vadr]
        if self.chain is not None:
            q, v = q @ self.chain.T, v @ self.chain.T
        return np.concatenate([q, v, np.asarray(act)[:, self.aadr]], axis=1)

    def write(self, z: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray) -> None:
        nc = len(self.qadr)
        q, v = z[:, :nc], z[:, nc:2 * nc]
        if self.chain is not None:
            inv = np.linalg.inv(self.chain)
            q, v = q @ inv.T, v @ inv.T
        qpos[:, self.qadr] = q
        qvel[:, self.vadr] = v
        act[:, self.aadr] = z[:, 2 * nc:]


def addresses(mechanism: Mechanism, model) -> StateMap:
    """The :class:`StateMap` of a mechanism's state table in `model`."""
    import mujoco
    chains = [v.joints for v in mechanism.coordinates]
    names = list(dict.fromkeys(j for c in chains for j in c))
    jids = ids_of(model, mujoco.mjtObj.mjOBJ_JOINT, names or [None], "joint", mechanism)
    aids = ids_of(model, mujoco.mjtObj.mjOBJ_ACTUATOR,
                  [v.actuator for v in mechanism.actuator_states], "actuator", mechanism)
    chain = None
    if any(len(c) != 1 for c in chains) or len(names) != len(chains):
        chain = np.array([[1.0 if j in c else 0.0 for j in names] for c in chains])
        if chain.shape[0] != chain.shape[1] or abs(np.linalg.det(chain)) < 0.5:
            raise ModelError(f"{mechanism.name}: the coordinates' joint chains "
                             f"({', '.join('+'.join(c) for c in chains)}) do not determine "
                             "one joint value per coordinate", argument="mechanism")
    return StateMap(np.asarray(model.jnt_qposadr[jids], dtype=int),
                    np.asarray(model.jnt_dofadr[jids], dtype=int),
                    np.asarray(model.actuator_actadr[aids], dtype=int), chain)
