"""The world outside the drone: a textured ground plane, a target moving by scripted patterns,
look-alike distractors, occluders (trees, a bridge) and slow lighting change.

Everything is a deterministic function of (seed, simulated time): the world needs no state
shared with the autopilot, so the camera can render it from the pose of the embedded
simulator or of a real PX4/ArduPilot SITL, given that autopilot's boot-time clock.
Coordinates: local NED metres around home (north, east), ground at down = 0.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

PATTERNS = ("mixed", "straight", "turns", "stop-and-go", "random-walk")
TARGET_KINDS = {"car": (4.5, 1.9), "person": (0.7, 0.7), "boat": (5.5, 2.2)}


@dataclass(frozen=True)
class WorldConfig:
    seed: int = 0
    duration_s: float = 600.0
    pattern: str = "mixed"
    target_kind: str = "car"
    max_speed: float = 12.0
    cruise_speed: float = 5.0
    start_ne: tuple[float, float] = (20.0, 0.0)
    distractors: int = 1
    trees: int = 40
    bridge: bool = True
    ground_extent_m: float = 256.0
    ground_px: int = 2048
    lighting_change: bool = True
    ground_seed: int | None = None  # None: the world seed; many worlds can share a few grounds (training)
    start_delay_s: float = 0.0  # the target waits this long (autopilot boot and takeoff) before moving
    # A scripted drive instead of random segments: (kind, seconds, speed m/s, turn rate rad/s) rows,
    # kind one of straight | turn | stop. After the script the target keeps its last speed and turn.
    script: tuple[tuple[str, float, float, float], ...] | None = None
    distractor_cross_s: float | None = None  # the first distractor crosses the target's path this long after it starts
    bridge_at_s: float | None = None  # the bridge spans the target's path where it is this long after it starts

    def __post_init__(self) -> None:
        if self.script is not None:
            rows = tuple(tuple(r) for r in self.script)
            for row in rows:
                if len(row) != 4 or row[0] not in ("straight", "turn", "stop") or float(row[1]) <= 0:
                    raise ValueError(f"script rows are (straight|turn|stop, seconds > 0, speed, turn rate), got {row}")
            object.__setattr__(self, "script", rows)
        if self.pattern not in PATTERNS:
            raise ValueError(f"pattern must be one of {', '.join(PATTERNS)}, got {self.pattern!r}")
        if self.target_kind not in TARGET_KINDS:
            raise ValueError(f"target_kind must be one of {', '.join(TARGET_KINDS)}, got {self.target_kind!r}")
        if not 0 < self.max_speed <= 30:
            raise ValueError("max_speed must be in (0, 30] m/s")


# The `make run` scenario: turns both ways, two stop-and-go halts, a look-alike crossing at 40 s
# and a bridge (a short occlusion) over the road at 75 s.
DEMO_SCRIPT = (("straight", 12.0, 5.0, 0.0), ("turn", 10.0, 5.0, 0.25), ("straight", 8.0, 6.0, 0.0),
               ("stop", 5.0, 0.0, 0.0), ("straight", 10.0, 6.0, 0.0), ("turn", 12.0, 5.0, -0.2),
               ("straight", 10.0, 7.0, 0.0), ("stop", 5.0, 0.0, 0.0), ("straight", 8.0, 5.0, 0.0),
               ("turn", 10.0, 4.0, 0.3), ("straight", 40.0, 5.0, 0.0))


def demo_world(seed: int = 0, **overrides) -> "WorldConfig":
    """The scripted follow-me scenario of `statrack fly --scenario demo` (and `make run`)."""
    fields = dict(seed=seed, target_kind="car", script=DEMO_SCRIPT, distractors=1, distractor_cross_s=40.0,
                  bridge=True, bridge_at_s=75.0, trees=25)
    fields.update(overrides)
    return WorldConfig(**fields)


# The soak scenario (`statrack fly --scenario endurance`): a target that stays followable for
# hours, so that a long flight measures the companion rather than the tracker's worst moment.
# The car drives one steady circle, 4 m/s on a 25 m radius (0.16 rad/s, a lap in 39 s), that
# keeps it within 70 m of home (so home steering never cuts in); no look-alike, no bridge, no
# trees. The demo and random scenarios lose the shipped model within minutes at some turn,
# crossing or occlusion, and a lost target ends the mission (the lost ladder's return).
ENDURANCE_SCRIPT = (("turn", 60.0, 4.0, 0.16),)


def endurance_world(seed: int = 0, **overrides) -> "WorldConfig":
    """The long-flight scenario of `statrack fly --scenario endurance` (benchmarks/bench_soak.py)."""
    fields = dict(seed=seed, target_kind="car", script=ENDURANCE_SCRIPT, distractors=0, bridge=False, trees=0)
    fields.update(overrides)
    return WorldConfig(**fields)


@dataclass(frozen=True)
class MovingObject:
    """A flat object on the ground; state(t) interpolates a trajectory sampled at `rate` Hz."""

    length: float
    width: float
    texture: np.ndarray  # [h, w, 3] uint8 RGB, long axis along the columns
    trajectory: np.ndarray  # [K, 5]: north, east, heading, v_north, v_east
    rate: float

    def state(self, t: float) -> np.ndarray:
        """(north, east, heading, v_north, v_east) at time t (clamped to the trajectory)."""
        x = min(max(t * self.rate, 0.0), len(self.trajectory) - 1.000001)
        i = int(x)
        a = x - i
        s = (1 - a) * self.trajectory[i] + a * self.trajectory[i + 1]
        d_heading = math.atan2(math.sin(self.trajectory[i + 1, 2] - self.trajectory[i, 2]),
                               math.cos(self.trajectory[i + 1, 2] - self.trajectory[i, 2]))
        s[2] = self.trajectory[i, 2] + a * d_heading
        return s

    def corners(self, t: float, height: float = 0.0) -> np.ndarray:
        """[4, 3] NED corners (front-left, front-right, back-right, back-left) at the object's height."""
        n, e, h = self.state(t)[:3]
        c, s = math.cos(h), math.sin(h)
        fwd, right = np.array([c, s]), np.array([-s, c])
        hl, hw = self.length / 2, self.width / 2
        pts = [fwd * hl - right * hw, fwd * hl + right * hw, -fwd * hl + right * hw, -fwd * hl - right * hw]
        return np.array([[n + p[0], e + p[1], -height] for p in pts])


@dataclass(frozen=True)
class Tree:
    north: float
    east: float
    height: float
    radius: float
    colour: tuple[int, int, int]


@dataclass(frozen=True)
class Bridge:
    """A deck at `height` above the ground, `width` wide, crossing the scene along `heading`."""

    north: float
    east: float
    heading: float
    length: float
    width: float
    height: float

    def corners(self) -> np.ndarray:
        c, s = math.cos(self.heading), math.sin(self.heading)
        fwd, right = np.array([c, s]), np.array([-s, c])
        hl, hw = self.length / 2, self.width / 2
        pts = [fwd * hl - right * hw, fwd * hl + right * hw, -fwd * hl + right * hw, -fwd * hl - right * hw]
        return np.array([[self.north + p[0], self.east + p[1], -self.height] for p in pts])


def _noise_texture(rng: np.random.Generator, size: int, scale: int, base: np.ndarray, spread: float) -> np.ndarray:
    """Smooth noise, mostly in brightness (as vegetation looks) with a little hue variation."""
    coarse = rng.normal(0.0, 1.0, size=(size // scale + 1, size // scale + 1, 3)).astype(np.float32)
    coarse[..., 1:] = 0.8 * coarse[..., :1] + 0.2 * coarse[..., 1:]
    coarse[..., 0] = 0.8 * coarse[..., 0] + 0.2 * coarse[..., 2]
    smooth = cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC)
    return np.clip(base * (1.0 + spread / 100.0 * smooth), 0, 255)


def make_ground(rng: np.random.Generator, size: int, extent_m: float) -> np.ndarray:
    """Grass and fields with roads: multi-scale colour noise, a few field patches and a road grid."""
    ground = 0.6 * _noise_texture(rng, size, 64, np.array([70.0, 110.0, 60.0]), 25.0)
    ground += 0.4 * _noise_texture(rng, size, 8, np.array([70.0, 110.0, 60.0]), 30.0)
    px_per_m = size / extent_m
    for _ in range(12):  # field patches of other crops
        x, y = rng.integers(0, size, size=2)
        w, h = rng.integers(int(10 * px_per_m), int(50 * px_per_m), size=2)
        colour = rng.uniform([90, 80, 40], [170, 150, 90])
        cv2.rectangle(ground, (int(x), int(y)), (int(x + w), int(y + h)), colour.tolist(), -1)
    for k in range(3):  # roads, both directions
        pos = int(rng.integers(0, size))
        width = max(int(6 * px_per_m), 2)
        grey = float(rng.uniform(90, 120))
        cv2.line(ground, (pos, 0), (pos, size), (grey, grey, grey), width)
        cv2.line(ground, (0, (pos + size // 3 * (k + 1)) % size), (size, (pos + size // 3 * (k + 1)) % size),
                 (grey, grey, grey), width)
    ground += rng.normal(0, 6, size=ground.shape).astype(np.float32)
    return np.clip(ground, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=16)
def ground_texture(seed: int, size: int, extent_m: float) -> np.ndarray:
    """The ground of a seed (cached: building one is the slow part of a world)."""
    ground = make_ground(np.random.default_rng([seed, 3]), size, extent_m)
    ground.setflags(write=False)
    return ground


def target_texture(rng: np.random.Generator, kind: str, hue_shift: float = 0.0) -> np.ndarray:
    """A top view 64 x 32 px: a body colour with a roof/cabin and a front marking."""
    body = np.array(rng.uniform([120, 20, 20], [230, 80, 80]))
    body = np.roll(body, int(hue_shift) % 3) if hue_shift else body
    tex = np.empty((32, 64, 3), np.float32)
    tex[:] = body
    tex += rng.normal(0, 8, size=tex.shape)
    if kind == "car":
        cv2.rectangle(tex, (18, 5), (44, 26), (body * 0.45).tolist(), -1)  # windows / roof
        cv2.rectangle(tex, (58, 4), (63, 27), (235, 235, 210), -1)  # bonnet stripe: the front
    elif kind == "boat":
        cv2.ellipse(tex, (32, 16), (30, 14), 0, 0, 360, (240, 240, 240), 3)
        cv2.rectangle(tex, (10, 10), (28, 22), (body * 0.5).tolist(), -1)
    else:  # person: head and shoulders from above
        tex[:] = (60, 60, 70)
        cv2.ellipse(tex, (32, 16), (26, 13), 0, 0, 360, body.tolist(), -1)
        cv2.circle(tex, (32, 16), 8, (60, 40, 30), -1)
    return np.clip(tex, 0, 255).astype(np.uint8)


def _integrate(cfg: WorldConfig, start: np.ndarray, heading: float, rate: float, control,
               home_radius: float, home_turn_limit: float) -> np.ndarray:
    """Drive a point mass into [K, 5] samples (north, east, heading, v_north, v_east).

    `control(t, applied_turn)` gives (target speed, turn rate) at t seconds after the start delay,
    knowing the turn rate applied the step before (home steering may have replaced its own); speed
    follows at 2 m/s^2 up and 3 m/s^2 down; beyond `home_radius` the turn steers back home."""
    steps = int((cfg.duration_s + cfg.start_delay_s) * rate) + 2
    dt = 1.0 / rate
    out = np.zeros((steps, 5))
    pos, speed = start.astype(np.float64).copy(), 0.0
    wait_steps = int(cfg.start_delay_s * rate)
    turn_rate = 0.0
    for k in range(steps):
        if k < wait_steps:
            out[k] = (pos[0], pos[1], heading, 0.0, 0.0)
            continue
        target_speed, turn_rate = control((k - wait_steps) * dt, turn_rate)
        speed += float(np.clip(target_speed - speed, -3.0 * dt, 2.0 * dt))  # braking 3, accelerating 2 m/s^2
        if float(np.hypot(*pos)) > home_radius:  # stay within reach
            error = math.atan2(-pos[1], -pos[0]) - heading
            turn_rate = float(np.clip(math.atan2(math.sin(error), math.cos(error)), -home_turn_limit,
                                      home_turn_limit))
        heading += turn_rate * dt * min(speed / 2.0, 1.0)
        velocity = speed * np.array([math.cos(heading), math.sin(heading)])
        out[k] = (pos[0], pos[1], heading, velocity[0], velocity[1])
        pos = pos + velocity * dt
    return out


def _trajectory(rng: np.random.Generator, cfg: WorldConfig, start: np.ndarray, heading: float, rate: float,
                pattern: str, cruise: float) -> np.ndarray:
    """Random segments of a pattern (straight, turns, stop-and-go, random walk), each 6-15 s."""
    dt = 1.0 / rate
    state = {"left": 0.0, "speed": cruise, "turn": 0.0, "kind": pattern}

    def control(_t: float, applied_turn: float) -> tuple[float, float]:
        state["turn"] = applied_turn  # a turn replaced by home steering stays replaced
        if state["left"] <= 0:
            kind = pattern if pattern != "mixed" else rng.choice(["straight", "turns", "stop-and-go", "random-walk"],
                                                                 p=[0.35, 0.3, 0.2, 0.15])
            state.update(kind=kind, left=float(rng.uniform(6.0, 15.0)), turn=0.0,
                         speed=float(np.clip(rng.normal(cruise, cruise / 3), 0.5, cfg.max_speed)))
            if kind == "turns":
                state["turn"] = float(rng.choice([-1, 1]) * rng.uniform(0.1, 0.35))
            elif kind == "stop-and-go" and rng.uniform() < 0.6:
                state.update(speed=0.0, left=float(rng.uniform(3.0, 6.0)))
            elif kind == "random-walk":
                state["turn"] = float(rng.normal(0, 0.3))
        if state["kind"] == "random-walk":
            state["turn"] = float(np.clip(state["turn"] + rng.normal(0, 0.5) * dt, -0.5, 0.5))
        state["left"] -= dt
        return state["speed"], state["turn"]

    return _integrate(cfg, start, heading, rate, control, home_radius=100.0, home_turn_limit=0.4)


def _scripted_trajectory(cfg: WorldConfig, start: np.ndarray, heading: float, rate: float) -> np.ndarray:
    """A WorldConfig.script driven with the same dynamics as the random drive, kept within 70 m."""
    bounds = np.cumsum([float(r[1]) for r in cfg.script])

    def control(t: float, _applied_turn: float) -> tuple[float, float]:
        row = cfg.script[min(int(np.searchsorted(bounds, t, side="right")), len(cfg.script) - 1)]
        return (0.0 if row[0] == "stop" else float(row[2])), (float(row[3]) if row[0] == "turn" else 0.0)

    return _integrate(cfg, start, heading, rate, control, home_radius=70.0, home_turn_limit=0.3)


def _crossing_trajectory(target: "MovingObject", at_s: float, cfg: WorldConfig, rate: float,
                         speed: float) -> np.ndarray:
    """A straight drive that crosses the target's path at right angles, at the target's position
    `at_s` seconds after it starts moving (so the two are side by side in the image then)."""
    n, e, heading = target.state(cfg.start_delay_s + at_s)[:3]
    ahead = 8.0  # pass in front of the target rather than through it
    n, e = n + ahead * math.cos(heading), e + ahead * math.sin(heading)
    cross = heading + math.pi / 2
    direction = np.array([math.cos(cross), math.sin(cross)])
    steps = int((cfg.duration_s + cfg.start_delay_s) * rate) + 2
    times = np.arange(steps) / rate - (cfg.start_delay_s + at_s)
    points = np.array([n, e]) + times[:, None] * speed * direction
    out = np.zeros((steps, 5))
    out[:, :2] = points
    out[:, 2] = cross
    out[:, 3:] = speed * direction
    return out


@dataclass
class World:
    config: WorldConfig
    ground: np.ndarray = field(repr=False)
    target: MovingObject = field(repr=False)
    distractors: list[MovingObject] = field(repr=False)
    trees: list[Tree] = field(repr=False)
    bridges: list[Bridge] = field(repr=False)
    light_phase: float = 0.0

    @classmethod
    def build(cls, config: WorldConfig | None = None) -> "World":
        cfg = config or WorldConfig()
        rng = np.random.default_rng([cfg.seed, 7])
        ground = ground_texture(cfg.seed if cfg.ground_seed is None else cfg.ground_seed, cfg.ground_px,
                                cfg.ground_extent_m)
        length, width = TARGET_KINDS[cfg.target_kind]
        rate = 20.0
        texture = target_texture(rng, cfg.target_kind)
        start = np.array(cfg.start_ne, dtype=np.float64)
        heading0 = float(rng.uniform(-math.pi, math.pi))
        path = _scripted_trajectory(cfg, start, heading0, rate) if cfg.script else \
            _trajectory(rng, cfg, start, heading0, rate, cfg.pattern, cfg.cruise_speed)
        target = MovingObject(length, width, texture, path, rate)
        distractors = []
        for k in range(cfg.distractors):
            # a look-alike that crosses the target's area: starts 40 m away, heads across it
            offset = rng.uniform(-math.pi, math.pi)
            d_start = start + 40.0 * np.array([math.cos(offset), math.sin(offset)])
            heading = offset + math.pi + rng.uniform(-0.3, 0.3)
            d_tex = np.clip(texture.astype(np.int16) + rng.integers(-20, 20), 0, 255).astype(np.uint8)
            if k == 0 and cfg.distractor_cross_s is not None:
                d_path = _crossing_trajectory(target, cfg.distractor_cross_s, cfg, rate, cfg.cruise_speed * 0.8)
            else:
                d_path = _trajectory(rng, cfg, d_start, heading, rate, "straight", cfg.cruise_speed * 0.8)
            distractors.append(MovingObject(length, width, d_tex, d_path, rate))
        trees = [Tree(float(rng.uniform(-120, 120)), float(rng.uniform(-120, 120)), float(rng.uniform(4, 9)),
                      float(rng.uniform(1.5, 3.5)), tuple(int(v) for v in rng.uniform([20, 60, 20], [50, 110, 45])))
                 for _ in range(cfg.trees)]
        bridges = [Bridge(float(rng.uniform(30, 60)), 0.0, float(rng.uniform(0, math.pi)), 300.0, 8.0, 7.0)] \
            if cfg.bridge else []
        if cfg.bridge and cfg.bridge_at_s is not None:  # across the target's path at that moment
            n, e, heading = target.state(cfg.start_delay_s + cfg.bridge_at_s)[:3]
            bridges = [Bridge(float(n), float(e), float(heading + math.pi / 2), 300.0, 6.0, 7.0)]
        return cls(cfg, ground, target, distractors, trees, bridges, float(rng.uniform(0, 2 * math.pi)))

    def brightness(self, t: float) -> float:
        """Slow lighting change (clouds): a factor in about [0.75, 1.15]."""
        if not self.config.lighting_change:
            return 1.0
        return 0.95 + 0.2 * math.sin(2 * math.pi * t / 47.0 + self.light_phase) * math.sin(
            2 * math.pi * t / 113.0 + 2 * self.light_phase)
