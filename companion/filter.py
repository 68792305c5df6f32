"""Target state: filterpy Kalman filters.

- `BoxFilter`: image-space filter on (cx, cy, w, h), constant velocity on the centre and (by
  default) a random walk on the size: smooths the tracker's box, coasts through short losses,
  predicts where to look.
- `GroundFilter`: ground-plane constant-velocity filter on (north, east, v_north, v_east),
  fed by the camera model; its velocity is the controller's feed-forward.
Measurements are gated by tracker score and by Mahalanobis distance to the prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from .config_overrides import with_overrides


@dataclass(frozen=True)
class FilterConfig:
    min_score: float = 0.3
    gate_mahalanobis: float = 4.0  # chi-like distance: sqrt(y^T S^-1 y), the ground filter's gate
    box_gate_mahalanobis: float = 8.0  # the box filter's gate on (cx, cy, w, h)
    box_measurement_px: float = 6.0
    box_accel_px: float = 60.0
    ground_measurement_m: float = 1.5
    ground_accel: float = 3.0
    max_coast_s: float = 2.0
    # The box filter's prediction is where the tracker searches the next frame (while the filter
    # has had a measurement within max_coast_s); off, the tracker searches around its own answer.
    guide_tracker: bool = True
    # After max_coast_s without a sighting the ground filter takes a point again only once this
    # many consecutive frames agree on a track, and then re-seeds on it: a lost tracker's stray
    # answers (a score just above its threshold on grass, one frame in five) each got in through
    # the widened gate or re-seeded it, restarting the lost ladder, so the vehicle chased them.
    # 1: the first point after the silence is taken (re-seeding when it is far).
    reacquire_sightings: int = 5
    # How the box filter models the box's size. "walk" (a random walk, box_size_rate_px of
    # drift per sqrt(s)): the size is smoothed but never extrapolated. "velocity" (constant
    # velocity, like the centre): a shrinking or growing trend is carried forward into the
    # search region, and the tracker's damped size starts from there, so a few frames of
    # under-sized boxes fed on themselves until the box collapsed to 10 px (demo seed 2).
    box_size_model: str = "walk"
    box_size_rate_px: float = 30.0
    # A new target from the operator re-seeds the ground filter on its first point when that
    # point is outside the gate (a different object); one inside it (the same target drawn
    # again) is fused, so the velocity estimate survives. Off, the estimate stayed on the old
    # target until it aged out (max_coast_s) and the new one was confirmed (reacquire_sightings).
    retarget_reseeds_ground: bool = True

    def __post_init__(self) -> None:
        if self.reacquire_sightings < 1:
            raise ValueError(f"reacquire_sightings must be at least 1, got {self.reacquire_sightings}")
        if self.box_size_model not in ("walk", "velocity"):
            raise ValueError(f"box_size_model must be walk or velocity, got {self.box_size_model!r}")
        if self.gate_mahalanobis <= 0 or self.box_gate_mahalanobis <= 0:
            raise ValueError("the gates (gate_mahalanobis, box_gate_mahalanobis) must be positive")
        if self.box_size_rate_px <= 0:
            raise ValueError(f"box_size_rate_px must be positive, got {self.box_size_rate_px}")

    def with_overrides(self, items: list[str]) -> "FilterConfig":
        """This config with KEY=VALUE settings changed (the CLI's --filter), each value parsed as the
        field's type; an unknown key or a bad value is a ValueError that names it."""
        return with_overrides(self, items, "filter")


def _gate(kf: KalmanFilter, z: np.ndarray) -> float:
    y = z - kf.H @ kf.x
    S = kf.H @ kf.P @ kf.H.T + kf.R
    return float(math.sqrt(max(float(y @ np.linalg.solve(S, y)), 0.0)))


class _CVFilter:
    """Constant-velocity filter on `dims` coordinates with time-varying dt.

    Coordinates listed in `walk_dims` are random walks instead (`walk_rate` of drift per
    sqrt(s)): their velocity is pinned at zero, so they are smoothed but never extrapolated.
    """

    def __init__(self, dims: int, measurement_std: float, accel_std: float,
                 walk_dims: tuple[int, ...] = (), walk_rate: float = 0.0) -> None:
        self.dims = dims
        self.accel_std = accel_std
        self.walk_dims = tuple(walk_dims)
        self.walk_rate = walk_rate
        self.kf = KalmanFilter(dim_x=2 * dims, dim_z=dims)
        self.kf.H = np.hstack([np.eye(dims), np.zeros((dims, dims))])
        self.kf.R = np.eye(dims) * measurement_std ** 2
        self.time: float | None = None
        self.last_update: float | None = None

    @property
    def initialised(self) -> bool:
        return self.time is not None

    def reset(self, z: np.ndarray, t: float, velocity: np.ndarray | None = None) -> None:
        self.kf.x = np.concatenate([z, np.zeros(self.dims) if velocity is None else velocity]).astype(float)
        velocity_var = np.full(self.dims, 25.0 * self.kf.R[0, 0])
        for i in self.walk_dims:
            self.kf.x[self.dims + i] = 0.0
            velocity_var[i] = 0.0
        self.kf.P = np.diag(np.concatenate([np.full(self.dims, self.kf.R[0, 0]), velocity_var]))
        self.time = self.last_update = t

    def predict_to(self, t: float) -> None:
        if self.time is None or t <= self.time:
            return
        dt = t - self.time
        d = self.dims
        F = np.eye(2 * d)
        F[:d, d:] = np.eye(d) * dt
        q = Q_discrete_white_noise(dim=2, dt=dt, var=self.accel_std ** 2)
        Q = np.zeros((2 * d, 2 * d))
        for i in range(d):
            Q[np.ix_([i, i + d], [i, i + d])] = q
        for i in self.walk_dims:
            F[i, d + i] = 0.0
            Q[np.ix_([i, i + d], [i, i + d])] = np.diag([self.walk_rate ** 2 * dt, 0.0])
        self.kf.F, self.kf.Q = F, Q
        self.kf.predict()
        self.time = t

    def state_at(self, t: float) -> np.ndarray:
        """The prediction at t without changing the filter."""
        if self.time is None:
            raise RuntimeError("filter not initialised")
        d = self.dims
        x = self.kf.x.copy()
        x[:d] += x[d:] * max(t - self.time, 0.0)
        return x


class BoxFilter(_CVFilter):
    def __init__(self, cfg: FilterConfig | None = None) -> None:
        self.cfg = cfg or FilterConfig()
        walk = (2, 3) if self.cfg.box_size_model == "walk" else ()
        super().__init__(4, self.cfg.box_measurement_px, self.cfg.box_accel_px, walk, self.cfg.box_size_rate_px)

    def update(self, box: tuple[float, float, float, float], score: float, t: float, found: bool = True) -> bool:
        """Fuse a tracker box if confident and consistent; returns whether it was accepted.

        `found` False: the tracker did not see the target and `box` is where it keeps looking
        (with guidance, this filter's own prediction). Within max_coast_s of the last sighting
        it is fused as a pseudo-measurement that holds the filter on its prediction: coasting
        would widen the gate and let a look-alike in during a half-second dip (the demo
        mission's second pass, benchmarks/bench_template_phases.py). It never counts as a
        sighting (`last_update` stays), so a target that stays lost still ages out of guidance.
        """
        x, y, w, h = box
        z = np.array([x + w / 2, y + h / 2, w, h], dtype=float)
        if not np.isfinite(z).all() or not math.isfinite(score) or w <= 0 or h <= 0:
            return False
        if not self.initialised:
            if not found:
                return False  # a kept box never starts a track
            self.reset(z, t)
            return True
        self.predict_to(t)
        if not found and t - (self.last_update or t) > self.cfg.max_coast_s:
            return False  # no fresh sighting to hold on to
        if score < self.cfg.min_score or _gate(self.kf, z) > self.cfg.box_gate_mahalanobis:
            return False
        self.kf.update(z)
        if found:
            self.last_update = t
        return True

    def box_at(self, t: float) -> tuple[float, float, float, float]:
        cx, cy, w, h = self.state_at(t)[:4]
        return float(cx - w / 2), float(cy - h / 2), float(w), float(h)


class GroundFilter(_CVFilter):
    def __init__(self, cfg: FilterConfig | None = None) -> None:
        self.cfg = cfg or FilterConfig()
        super().__init__(2, self.cfg.ground_measurement_m, self.cfg.ground_accel)
        self._candidate: _CVFilter | None = None  # a track being confirmed after a long silence
        self._candidate_count = 0
        self._new_target = False  # the next point is the first of an operator's new target

    def miss(self) -> None:
        """A frame without a sighting: a track being confirmed after a silence must start again."""
        self._candidate = None

    def retarget(self) -> None:
        """The operator picked a new target: its first point re-seeds the filter unless it agrees
        with the estimate (FilterConfig.retarget_reseeds_ground)."""
        self._new_target = self.cfg.retarget_reseeds_ground

    def update(self, point_ne: np.ndarray, t: float, measurement_std: float | None = None) -> bool:
        z = np.asarray(point_ne, dtype=float)
        if not np.isfinite(z).all():
            return False
        if measurement_std is not None:
            self.kf.R = np.eye(2) * max(measurement_std, 0.1) ** 2
        if not self.initialised:
            self._new_target = False
            self.reset(z, t)
            return True
        self.predict_to(t)
        if self._new_target:
            self._new_target = False
            self._candidate = None
            if _gate(self.kf, z) > self.cfg.gate_mahalanobis:
                self.reset(z, t)
                return True
        stale = t - (self.last_update or t) > self.cfg.max_coast_s
        if stale and self.cfg.reacquire_sightings > 1:
            # After a long silence the gate has grown tens of metres wide and the estimate says
            # little: any point, near or far, must first be confirmed by consecutive frames.
            return self._confirm(z, t)
        if _gate(self.kf, z) > self.cfg.gate_mahalanobis:
            # a jump this large is a different object or a bad fix: re-seed only after long silence
            if stale:
                self.reset(z, t)
                return True
            self._candidate = None
            return False
        self._candidate = None
        self.kf.update(z)
        self.last_update = t
        return True

    def _confirm(self, z: np.ndarray, t: float) -> bool:
        cand = self._candidate
        if cand is not None:
            cand.predict_to(t)
            if _gate(cand.kf, z) > self.cfg.gate_mahalanobis:
                cand = None
        if cand is None:
            cand = _CVFilter(2, self.cfg.ground_measurement_m, self.cfg.ground_accel)
            cand.kf.R = self.kf.R.copy()
            cand.reset(z, t)
            self._candidate_count = 1
        else:
            cand.kf.R = self.kf.R.copy()
            cand.kf.update(z)
            self._candidate_count += 1
        if self._candidate_count >= self.cfg.reacquire_sightings:
            self.reset(z, t, velocity=cand.kf.x[2:])  # reached only with reacquire_sightings >= 2
            self._candidate = None
            return True
        self._candidate = cand
        return False

    def age(self, t: float) -> float:
        return math.inf if self.last_update is None else t - self.last_update
