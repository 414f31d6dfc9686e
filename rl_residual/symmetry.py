"""Left-right mirror of observations and actions, for rsl_rl's symmetry extension (mirror loss).

A trot (or a biped walk) is left-right symmetric up to half a gait cycle: mirroring the robot about
its sagittal plane swaps the two diagonal leg pairs, i.e. shifts the gait by half a period. A policy
that is not equivariant under that mirror can treat the two halves of the cycle differently: a limp,
seen as base-velocity oscillation at the gait frequency (one surge per cycle instead of one per
step). Mittal et al., "Symmetry Considerations for Learning Task Symmetric Robot Policies"
(ICRA 2024) add a mirror loss ``|pi(M_o o) - M_a pi(o)|^2`` to PPO; rsl_rl implements it and
calls :func:`mirror_augmentation` here (``TrainCfg.mirror_loss_coeff > 0``).

Per-foot gait features are permuted with the feet (each foot keeps its own phase), which *is* the
half-period shift. Every observation term declares its mirror rule in the registry
(:data:`rl_residual.observations.OBS_TERMS`; :data:`SOURCE_MIRROR` is a view of it). A group
with a term that has none (a new source), or whose per-entry scale is not the same on mirror twins,
is inexact: its mirror leaves those entries as they are. The mirror loss uses the actor's group only,
and :func:`rl_residual.training.make_runner` refuses an inexact one.

Limitation: the actor's observation normaliser is fitted on the rollouts, not on their mirror
images; with asymmetric command ranges (e.g. only positive lateral velocities) the mirrored inputs
fall outside what it has seen.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import torch
from tensordict import TensorDict

from rl_residual.config import ObsTermCfg
from rl_residual.observations import OBS_TERMS
from robots import Robot
from robots.symmetry import POLAR_SIGN, SagittalMirror, sagittal_mirror

__all__ = ["SOURCE_MIRROR", "GroupMirror", "ObservationMirror", "group_mirror", "mirror_augmentation"]

#: term -> its mirror rule, a read-only view of the registry (:data:`rl_residual.observations.OBS_TERMS`,
#: where each rule is declared with its term): "joints" | "feet" | "contact_vectors" (3 per contact
#: point, world frame) | a sign vector.
SOURCE_MIRROR: Mapping[str, str | np.ndarray] = MappingProxyType(
    {name: t.mirror for name, t in OBS_TERMS.items() if t.mirror is not None}
)


@dataclass(frozen=True)
class GroupMirror:
    """Mirror of one flat observation group: ``mirrored[..., i] = sign[i] * obs[..., index[i]]``.

    Attributes:
        index, sign: (size,). exact: False when some term has no mirror rule (left unchanged).
        unmirrored: names of such terms.
    """

    index: np.ndarray
    sign: np.ndarray
    exact: bool
    unmirrored: tuple[str, ...]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs)[..., self.index] * self.sign.astype(np.asarray(obs).dtype)


def _term_map(source: str, dim: int, mirror: SagittalMirror) -> tuple[np.ndarray, np.ndarray] | None:
    term = OBS_TERMS.get(source)
    rule = None if term is None else term.mirror
    if rule is None:
        return None
    if isinstance(rule, str):
        if rule == "joints":
            perm, sign = mirror.joint_perm, mirror.joint_sign
        elif rule == "feet":
            perm, sign = mirror.foot_perm, np.ones(len(mirror.foot_perm))
        else:  # contact_vectors: (nc, 3) flattened, each a polar vector at the twin contact point
            perm = (3 * mirror.contact_perm[:, None] + np.arange(3)).reshape(-1)
            sign = np.tile(POLAR_SIGN, len(mirror.contact_perm))
    else:
        perm, sign = np.arange(len(rule)), np.asarray(rule, dtype=float)
    if len(perm) != dim:
        raise ValueError(f"mirror of {source}: the rule has {len(perm)} entries, the source has {dim}")
    return perm, sign


def group_mirror(
    layout: list[dict], mirror: SagittalMirror, terms: tuple[ObsTermCfg, ...] | None = None
) -> GroupMirror:
    """The mirror of a group from its named layout (:meth:`ObservationGroup.layout`).

    Args:
        layout: term slots ``{name, dim, history, start}`` (a term's name is its source's).
        mirror: the robot's :class:`SagittalMirror`.
        terms: the group's term configs, to check that per-entry scales are equal on mirror twins
            (the scale is applied before the mirror); None = scalar scales assumed.
    """
    size = max((s["start"] + s["dim"] * s["history"] for s in layout), default=0)
    index, sign = np.arange(size), np.ones(size)
    dims = {s["name"]: s["dim"] for s in layout}
    scales = {
        t.name: np.broadcast_to(np.asarray(t.scale, float), (dims[t.name],)) for t in terms or () if t.name in dims
    }
    unmirrored = []
    for s in layout:
        m = _term_map(s["name"], s["dim"], mirror)
        if m is not None and s["name"] in scales and not np.allclose(scales[s["name"]][m[0]], scales[s["name"]]):
            m = None
        if m is None:
            unmirrored.append(s["name"])
            continue
        perm, sg = m
        for h in range(s["history"]):
            block = s["start"] + h * s["dim"]
            index[block : block + s["dim"]] = block + perm
            sign[block : block + s["dim"]] = sg
    return GroupMirror(index, sign, not unmirrored, tuple(unmirrored))


class ObservationMirror:
    """Mirror maps of every observation group and of the action, for one environment layout.

    Args:
        robot: the robot (its :func:`robots.symmetry.sagittal_mirror`).
        layouts: group -> named layout (:meth:`ObservationGroup.layout`).
        terms: group -> its term configs (scale checks, see :func:`group_mirror`).

    The action is one value per joint (hybrid residual, pure-RL offset): mirrored as joints.

    Raises:
        ValueError: the robot model is not left-right symmetric.
    """

    def __init__(
        self,
        robot: Robot,
        layouts: dict[str, list[dict]],
        terms: dict[str, tuple[ObsTermCfg, ...]] | None = None,
    ) -> None:
        self.robot_mirror = sagittal_mirror(robot)
        terms = terms or {}
        self.groups = {g: group_mirror(layout, self.robot_mirror, terms.get(g)) for g, layout in layouts.items()}
        self._torch: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def action(self, a: np.ndarray) -> np.ndarray:
        """Mirror (..., nj) actions."""
        return self.robot_mirror.joints(a)

    def _maps(self, key: str, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        if key not in self._torch or self._torch[key][0].device != device:
            if key == "__action__":
                idx, sign = self.robot_mirror.joint_perm, self.robot_mirror.joint_sign
            else:
                idx, sign = self.groups[key].index, self.groups[key].sign
            self._torch[key] = (
                torch.as_tensor(idx, dtype=torch.long, device=device),
                torch.as_tensor(sign, dtype=torch.float32, device=device),
            )
        return self._torch[key]

    def mirror_tensor(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """Mirror a (B, size) tensor of group ``key`` (or ``"__action__"``)."""
        idx, sign = self._maps(key, x.device)
        return x[:, idx] * sign.to(x.dtype)


def mirror_augmentation(
    env: object, obs: TensorDict | None = None, actions: torch.Tensor | None = None
) -> tuple[TensorDict | None, torch.Tensor | None]:
    """rsl_rl ``data_augmentation_func``: originals followed by their mirror images, (2B, ...) each.

    ``env`` must have a ``mirror`` attribute (:class:`ObservationMirror`), as
    :class:`rl_residual.vec_env.ResidualVecEnv` does.
    """
    mirror: ObservationMirror = env.mirror  # type: ignore[attr-defined]
    obs_aug = None
    if obs is not None:
        mirrored = {k: mirror.mirror_tensor(k, obs[k]) for k in obs.keys()}
        obs_aug = torch.cat([obs, TensorDict(mirrored, batch_size=obs.batch_size, device=obs.device)], dim=0)
    act_aug = None
    if actions is not None:
        act_aug = torch.cat([actions, mirror.mirror_tensor("__action__", actions)], dim=0)
    return obs_aug, act_aug
