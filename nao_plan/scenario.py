"""Scenarios: where the robot stands, where the ball lies, where it must go.

Field frame: origin at the field centre, x towards the opponent goal, metres
and radians.  A `Scenario` is one placement, a `ScenarioBatch` many, with a
leading batch axis.  Obstacles are discs (other robots); a batch pads them to a
common count with radius 0, which means "no obstacle".
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from nao_plan.checks import finite_number, is_real, shown


@dataclasses.dataclass(frozen=True)
class Field:
    """The RoboCup 3D league's field of 2011; points may lie up to `border` beyond its lines."""

    length: float = 21.0  # m, along x
    width: float = 14.0  # m, along y
    border: float = 0.0  # m

    def __post_init__(self):
        for name in ("length", "width", "border"):
            finite_number(f"field.{name}", getattr(self, name), allow_minimum=name == "border")

    @property
    def half_extent(self) -> tuple[float, float]:
        return self.length / 2 + self.border, self.width / 2 + self.border

    def point(self, name: str, value) -> tuple[float, float]:
        """`value` as a point (x, y) on the field, else ValueError naming `name` and the allowed range."""
        x, y = _floats(name, value, 2)
        hx, hy = self.half_extent
        if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= hx and abs(y) <= hy):
            raise ValueError(f"{name}: must be on the field, |x| <= {hx:g} m and |y| <= {hy:g} m (got x={x:g}, "
                             f"y={y:g})")
        return x, y


def _floats(name: str, value, n: int) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)):  # a string iterates as characters: "123" is not (1, 2, 3)
        raise ValueError(f"{name}: must be {n} numbers, not a string (got {shown(value)})")
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{name}: must be {n} numbers (got {shown(value)})") from None
    # A bool is not a number here (True would be read as 1), nor a complex one (float would drop its imaginary part).
    if any(isinstance(v, (bool, np.bool_, complex, np.complexfloating, str, bytes)) for v in items):
        raise ValueError(f"{name}: must be {n} real numbers (got {shown(value)})")
    try:
        out = tuple(float(v) for v in items)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}: must be {n} numbers (got {shown(value)})") from None
    if len(out) != n:
        raise ValueError(f"{name}: must be {n} numbers (got {len(out)})")
    big = [v for v in out if math.isfinite(v) and abs(v) > _FLOAT32_MAX]
    if big:
        raise ValueError(f"{name}: must be numbers within float32's range, |v| <= {_FLOAT32_MAX:.3g} (got {big[0]:g})")
    return out



_FLOAT32_MAX = float(np.finfo(np.float32).max)
# m: a ball whose centre lies nearer the robot's than this overlaps its torso (a box 0.10 m deep: half of it, and the
# ball's 0.042 m radius; `../shared/nao-facts.md`'s figures of the 2011 model).
BALL_ON_ROBOT = 0.05 + 0.042


def _real(name: str, value) -> np.ndarray:
    """`value` as a float64 array of real numbers within float32's range (the search's precision), else ValueError."""
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name}: must be real numbers (got an array of {a.dtype})")
    a = a.astype(np.float64)
    big = np.isfinite(a) & (np.abs(a) > _FLOAT32_MAX)
    if big.any():
        raise ValueError(f"{name}: must be numbers within float32's range, |v| <= {_FLOAT32_MAX:.3g} (got "
                         f"{a[big].flat[0]:g})")
    return a


def wrap_angle(angle):
    """Angles in [-pi, pi), computed in float64 (a float32 search would lose a large angle's radians)."""
    angle = np.asarray(angle, np.float64)
    finite = np.isfinite(angle)
    return np.where(finite, np.remainder(np.where(finite, angle, 0.0) + np.pi, 2 * np.pi) - np.pi, angle)


@dataclasses.dataclass(frozen=True)
class Scenario:
    robot: tuple[float, float, float]  # x, y (m), heading (rad; planned modulo 2 pi, wrapped in float64)
    ball: tuple[float, float]
    target: tuple[float, float]
    obstacles: tuple[tuple[float, float, float], ...] = ()  # x, y, radius (m)

    def __post_init__(self):
        object.__setattr__(self, "robot", _floats("robot", self.robot, 3))
        object.__setattr__(self, "ball", _floats("ball", self.ball, 2))
        object.__setattr__(self, "target", _floats("target", self.target, 2))
        obstacles = tuple(_floats(f"obstacles[{i}]", o, 3) for i, o in enumerate(self.obstacles))
        for i, o in enumerate(obstacles):
            # Radius 0 marks padding in a ScenarioBatch; an obstacle a user names must be one.
            if not o[2] > 0:
                raise ValueError(f"obstacles[{i}]: radius must be in (0, 5] m (got {o[2]:g})")
        object.__setattr__(self, "obstacles", obstacles)

    def batch(self) -> "ScenarioBatch":
        obstacles = np.array(self.obstacles, np.float64).reshape(1, len(self.obstacles), 3)
        return ScenarioBatch(np.array([self.robot]), np.array([self.ball]), np.array([self.target]), obstacles)


@dataclasses.dataclass(frozen=True, eq=False)
class ScenarioBatch:
    robot: np.ndarray  # [B, 3] float32; the heading wrapped into [-pi, pi) (in float64, before the cast)
    ball: np.ndarray  # [B, 2]
    target: np.ndarray  # [B, 2]
    obstacles: np.ndarray  # [B, K, 3]; radius 0 pads

    def __post_init__(self):
        for name, width in (("robot", 3), ("ball", 2), ("target", 2)):
            v = _real(name, getattr(self, name))
            if v.ndim != 2 or v.shape[1] != width:
                raise ValueError(f"{name}: must have shape [B, {width}] (got {v.shape})")
            if name == "robot":
                v = np.concatenate([v[:, :2], wrap_angle(v[:, 2:])], axis=1)
            object.__setattr__(self, name, v.astype(np.float32))
        obstacles = _real("obstacles", self.obstacles).astype(np.float32)
        if obstacles.ndim == 2 and obstacles.shape[1] == 0:
            obstacles = obstacles.reshape(len(obstacles), 0, 3)
        if obstacles.ndim != 3 or obstacles.shape[2] != 3:
            raise ValueError(f"obstacles: must have shape [B, K, 3] (got {obstacles.shape})")
        object.__setattr__(self, "obstacles", obstacles)
        sizes = {len(self.robot), len(self.ball), len(self.target), len(self.obstacles)}
        if len(sizes) != 1:
            raise ValueError(f"scenarios: robot, ball, target and obstacles must share the batch size (got {sizes})")

    def __len__(self) -> int:
        return len(self.robot)

    def __getitem__(self, i: int) -> Scenario:
        obstacles = tuple(tuple(float(v) for v in o) for o in self.obstacles[i] if o[2] > 0)
        return Scenario(tuple(self.robot[i].tolist()), tuple(self.ball[i].tolist()),
                        tuple(self.target[i].tolist()), obstacles)

    def slice(self, start: int, stop: int) -> "ScenarioBatch":
        if start == 0 and stop >= len(self):  # the whole batch (immutable: itself)
            return self
        return ScenarioBatch(self.robot[start:stop], self.ball[start:stop], self.target[start:stop],
                             self.obstacles[start:stop])

    def take(self, rows) -> "ScenarioBatch":
        """The scenarios at the given indices."""
        return ScenarioBatch(self.robot[rows], self.ball[rows], self.target[rows], self.obstacles[rows])

    def pad_to(self, size: int) -> "ScenarioBatch":
        """The batch padded to `size` (for a fixed compiled shape) by copies of its last scenario with the ball
        on the target: solved at the start, they cost a search nothing and take no room from the others."""
        extra = size - len(self)
        if extra <= 0:
            return self
        rep = lambda a: np.concatenate([a, np.repeat(a[-1:], extra, axis=0)])
        return ScenarioBatch(rep(self.robot), np.concatenate([self.ball, np.repeat(self.target[-1:], extra, axis=0)]),
                             rep(self.target), rep(self.obstacles))


def as_batch(scenarios) -> ScenarioBatch:
    if isinstance(scenarios, ScenarioBatch):
        return scenarios
    if isinstance(scenarios, Scenario):
        return scenarios.batch()
    try:
        items = list(scenarios)
    except TypeError:  # None, a number
        items = []
    if not items or not all(isinstance(s, Scenario) for s in items):
        raise ValueError("scenarios: must be a Scenario, a ScenarioBatch or a non-empty list of Scenarios")
    k = max(len(s.obstacles) for s in items)
    obstacles = np.zeros((len(items), k, 3), np.float32)
    for i, s in enumerate(items):
        if s.obstacles:
            obstacles[i, :len(s.obstacles)] = s.obstacles
    return ScenarioBatch(np.array([s.robot for s in items]), np.array([s.ball for s in items]),
                         np.array([s.target for s in items]), obstacles)


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def validate(batch: ScenarioBatch, field: Field, target_radius: float, robot_radius: float) -> None:
    """Raise ValueError, naming the field and the allowed range, on the first bad scenario."""
    if len(batch) == 0:
        raise ValueError("scenarios: the batch is empty; give at least one scenario")
    where = (lambda i: f"scenario {i}: ") if len(batch) > 1 else (lambda i: "")
    hx, hy = field.half_extent
    # The robot's, the ball's and the target's numbers side by side, each check one operation over all of them
    # (a plan of one scenario pays per numpy call): [B, 7] x, y, heading; x, y; x, y.
    values = np.concatenate([batch.robot, batch.ball, batch.target], 1)
    finite = np.isfinite(values)
    xy = values[:, [0, 1, 3, 4, 5, 6]]
    off = (np.abs(xy[:, 0::2]) > hx) | (np.abs(xy[:, 1::2]) > hy)  # [B, 3]
    if not finite.all() or off.any():  # each field's numbers reported not finite before off the field
        for k, (name, columns) in enumerate((("robot", slice(0, 3)), ("ball", slice(3, 5)), ("target", slice(5, 7)))):
            v = values[:, columns]
            bad = ~np.all(finite[:, columns], axis=1)
            if bad.any():
                i = _first_bad(bad)
                raise ValueError(f"{where(i)}{name}: must be finite numbers (got {v[i].tolist()})")
            if off[:, k].any():
                i = _first_bad(off[:, k])
                raise ValueError(f"{where(i)}{name}: must lie on the field, |x| <= {hx:g} m and |y| <= {hy:g} m "
                                 f"(got x={v[i, 0]:g}, y={v[i, 1]:g})")
    to_ball, to_target = xy[:, 2:4] - xy[:, 0:2], xy[:, 4:6] - xy[:, 2:4]
    on_robot = np.hypot(to_ball[:, 0], to_ball[:, 1]) < BALL_ON_ROBOT
    if on_robot.any():
        i = _first_bad(on_robot)
        raise ValueError(f"{where(i)}ball: must lie outside the robot, more than {BALL_ON_ROBOT:g} m from its centre "
                         f"(got {math.dist(batch.ball[i], batch.robot[i, :2]):.3g} m)")
    gap = np.hypot(to_target[:, 0], to_target[:, 1])
    near = gap <= target_radius
    if near.any():
        i = _first_bad(near)
        raise ValueError(f"{where(i)}target: must be more than target_radius={target_radius:g} m from the ball "
                         f"(got {gap[i]:.3g} m; the ball already lies in the target)")
    obs = batch.obstacles
    if obs.shape[1]:
        bad = ~np.all(np.isfinite(obs), axis=2) | (obs[..., 2] < 0) | (obs[..., 2] > 5)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(f"{where(i)}obstacles[{j}]: must be finite x, y and a radius in (0, 5] m "
                             f"(got {obs[i, j].tolist()})")
        off = ((np.abs(obs[..., 0]) > hx) | (np.abs(obs[..., 1]) > hy)) & (obs[..., 2] > 0)
        if off.any():
            i, j = np.argwhere(off)[0]
            raise ValueError(f"{where(i)}obstacles[{j}]: its centre must lie on the field, |x| <= {hx:g} m and |y| <= "
                             f"{hy:g} m (got {obs[i, j].tolist()})")
        inside = (np.hypot(obs[..., 0] - batch.robot[:, None, 0], obs[..., 1] - batch.robot[:, None, 1])
                  < obs[..., 2] + robot_radius) & (obs[..., 2] > 0)
        if inside.any():
            i, j = np.argwhere(inside)[0]
            raise ValueError(f"{where(i)}obstacles[{j}]: the robot's start must be more than radius + "
                             f"robot_radius={robot_radius:g} m from its centre (got {obs[i, j].tolist()})")


RANDOM_CHUNK = 1 << 20  # scenarios drawn at once by `random_scenarios` (a draw takes about 0.5 KB a scenario)


def random_scenarios(key, n: int, field: Field = Field(), robot_distance=(0.5, 5.0),
                     target_distance=(1.0, 7.0), ball_margin: float = 0.5) -> ScenarioBatch:
    """`n` random placements, reproducible from `key`.

    The ball is uniform on the field `ball_margin` inside its lines; the robot is
    uniform in the annulus `robot_distance` around the ball with a uniform
    heading; the target is at a distance uniform in `target_distance` from the
    ball in a uniform direction.  Robot and target are drawn 32 times and the
    first draw on the field is kept (one in all 32 is off the field only when
    the annulus hardly touches it; that scenario keeps its first draw, clipped
    onto the field).  More than `RANDOM_CHUNK` are drawn a chunk at a time, chunk
    i from `jax.random.fold_in(key, i)`.
    """
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"n: must be an integer >= 1 (got {n!r})")
    n = int(n)
    if not (isinstance(key, jax.Array) and (jnp.issubdtype(key.dtype, jax.dtypes.prng_key) or key.shape == (2,))):
        raise ValueError(f"key: must be a JAX random key, e.g. jax.random.key(0) (got {type(key).__name__})")
    for name, distances in (("robot_distance", robot_distance), ("target_distance", target_distance)):
        lo, hi = _floats(name, distances, 2)
        if not (0 <= lo <= hi and math.isfinite(hi)):
            raise ValueError(f"{name}: must be (low, high) m with 0 <= low <= high, finite (got {(lo, hi)})")
    hx, hy = field.length / 2, field.width / 2
    if not (is_real(ball_margin) and 0 <= ball_margin < min(hx, hy)):
        raise ValueError(f"ball_margin: must be in [0, {min(hx, hy):g}) m (got {ball_margin})")
    if n > RANDOM_CHUNK:  # drawn in chunks (keys folded in by chunk), so that the 32 draws need bounded memory
        parts = [random_scenarios(jax.random.fold_in(key, i), min(RANDOM_CHUNK, n - start), field, robot_distance,
                                  target_distance, ball_margin) for i, start in enumerate(range(0, n, RANDOM_CHUNK))]
        return ScenarioBatch(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                               ("robot", "ball", "target", "obstacles")))
    draws = 32
    k_ball, k_robot, k_target = jax.random.split(key, 3)
    ball = jax.random.uniform(k_ball, (n, 2), minval=jnp.array([-hx, -hy]) + ball_margin,
                              maxval=jnp.array([hx, hy]) - ball_margin)

    def around(k, lo, hi):
        k_r, k_a = jax.random.split(k)
        # Uniform in the annulus: the squared radius is uniform.
        r = jnp.sqrt(jax.random.uniform(k_r, (n, draws), minval=lo ** 2, maxval=hi ** 2))
        a = jax.random.uniform(k_a, (n, draws), minval=-jnp.pi, maxval=jnp.pi)
        p = ball[:, None, :] + r[..., None] * jnp.stack([jnp.cos(a), jnp.sin(a)], -1)
        on = (jnp.abs(p[..., 0]) <= hx) & (jnp.abs(p[..., 1]) <= hy)
        first = jnp.argmax(on, axis=1)
        chosen = jnp.take_along_axis(p, first[:, None, None], axis=1)[:, 0]
        return jnp.clip(chosen, jnp.array([-hx, -hy]), jnp.array([hx, hy]))

    k_robot, k_heading = jax.random.split(k_robot)
    robot_xy = around(k_robot, *robot_distance)
    heading = jax.random.uniform(k_heading, (n, 1), minval=-jnp.pi, maxval=jnp.pi)
    target = around(k_target, *target_distance)
    return ScenarioBatch(np.asarray(jnp.concatenate([robot_xy, heading], 1)), np.asarray(ball),
                         np.asarray(target), np.zeros((n, 0, 3), np.float32))
