"""The wheelchair (unicycle kinematics) and its rider (route choice, stops, joystick noise).

Units: metres, seconds, radians; yaw counter-clockwise from world +x.

The rider drives along the centre of the sidewalks between the corners of the city's
navigation graph. At every corner it chooses among the ways on (left, right, straight, each
possibly across a zebra crossing) and sometimes turns back; mid-way it may stop, hesitate
(slow down with an unsteady heading) or turn around. Its commands pass through a
joystick-like noise (Ornstein-Uhlenbeck on speed and turn rate) and the vehicle's limits
(speed, acceleration, turn rate). It slows near obstacles and never enters an occupied cell:
a step that would is not taken (the chair stops and turns towards its path). An obstacle
standing on the centre line (``World.obstacles``) is passed on the block's side: the path
bends ``detour`` metres sideways from ``detour_length`` metres before it to as far after
(fully aside within DETOUR_FULL metres of it). It never drives into a walker
(``intentnav.sim.walkers``): behind a slower one it slows down and follows.

So the future is multi-modal, and the scene explains part of it: walls, buildings, benches
and parked cars rule out some of the directions a motion model alone would propose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from intentnav.sim.walkers import Walkers, detour_offset, edge_obstacles
from intentnav.sim.world import World

DETOUR_FULL = 2.5  # metres before (and after) an obstacle within which the path is fully aside


@dataclass(frozen=True)
class RiderConfig:
    dt: float = 0.05  # control and odometry period (20 Hz)
    # A power chair or mobility scooter (6-10 km/h) at the paper's scale: its scene-free random
    # ADE / FDE of 1.88 / 4.03 m over 4 s imply 1.5-2 m/s; at 0.7-1.4 m/s the sidewalk hardly
    # constrained the GAN's spread (DEVELOPERS.md, "Why the simulator's rider is as fast as it is").
    max_speed: float = 2.5
    cruise: tuple[float, float] = (1.2, 2.2)  # cruise speed range, drawn per edge
    max_accel: float = 0.6
    max_decel: float = 1.2
    max_turn_rate: float = 1.0
    max_turn_accel: float = 2.5
    lookahead: float = 1.6
    heading_gain: float = 1.8
    turn_weights: tuple[float, float, float] = (0.4, 0.3, 0.3)  # straight, left, right
    p_turn_back_corner: float = 0.06
    p_turn_back: float = 0.004  # per second, mid-edge
    p_stop: float = 0.012  # per second
    stop_duration: tuple[float, float] = (1.0, 5.0)
    p_wait_crossing: float = 0.5
    p_hesitate: float = 0.02  # per second
    hesitate_duration: tuple[float, float] = (1.0, 3.0)
    speed_noise: float = 0.06
    turn_noise: float = 0.2
    noise_tau: float = 0.8
    detour: float = 1.0  # metres sideways around an obstacle on the path
    detour_length: float = 5.0  # metres before (and after) an obstacle over which the path bends


@dataclass
class VehicleState:
    x: float
    y: float
    yaw: float
    v: float = 0.0
    omega: float = 0.0


def _wrap(a: float) -> float:
    return (a + np.pi) % (2 * np.pi) - np.pi


class Rider:
    """Drives one vehicle through a world; ``step()`` advances one ``cfg.dt``."""

    def __init__(
        self, world: World, cfg: RiderConfig, rng: np.random.Generator, walkers: Walkers | None = None
    ) -> None:
        self.world, self.cfg, self.rng = world, cfg, rng
        self.walkers = walkers  # stepped with the chair; it never drives into one
        self.adj: dict[int, list[tuple[int, int]]] = {}
        for (a, b), kind in zip(world.edges, world.edge_kind, strict=True):
            self.adj.setdefault(int(a), []).append((int(b), int(kind)))
            self.adj.setdefault(int(b), []).append((int(a), int(kind)))
        start = int(rng.integers(len(world.nodes)))
        nxt, kind = self.adj[start][int(rng.integers(len(self.adj[start])))]
        p, q = world.nodes[start], world.nodes[nxt]
        self.state = VehicleState(float(p[0]), float(p[1]), float(np.arctan2(q[1] - p[1], q[0] - p[0])))
        self.prev, self.target, self.kind = start, nxt, kind
        self.cruise = self._cruise()
        self.pause = 0.0  # seconds of standing still left
        self.hesitate = 0.0
        self.noise_v = 0.0
        self.noise_w = 0.0
        self.time = 0.0
        self.blocked_steps = 0

    def _cruise(self) -> float:
        lo, hi = self.cfg.cruise
        return float(self.rng.uniform(lo, hi))

    def _choose_next(self) -> None:
        """At node ``self.target``: choose the next node (left/right/straight/back)."""
        here, came = self.target, self.prev
        w = self.world.nodes
        heading = np.arctan2(w[here][1] - w[came][1], w[here][0] - w[came][0])
        options = [(n, k) for n, k in self.adj[here] if n != came]
        if not options or self.rng.random() < self.cfg.p_turn_back_corner:
            options = [(came, next(k for n, k in self.adj[here] if n == came))]
        else:
            ws, ww, wr = self.cfg.turn_weights
            weights = []
            for n, _ in options:
                turn = _wrap(np.arctan2(w[n][1] - w[here][1], w[n][0] - w[here][0]) - heading)
                weights.append(ws if abs(turn) < np.pi / 6 else (ww if turn > 0 else wr))
            pick = self.rng.choice(len(options), p=np.asarray(weights) / np.sum(weights))
            options = [options[pick]]
        self.prev, (self.target, self.kind) = here, options[0]
        self.cruise = self._cruise()
        if self.kind == 1 and self.rng.random() < self.cfg.p_wait_crossing:
            self.pause = float(self.rng.uniform(0.5, 3.0))

    def _lookahead_point(self) -> np.ndarray:
        """The point ``lookahead`` metres ahead along the current edge (pure pursuit)."""
        a, b = self.world.nodes[self.prev], self.world.nodes[self.target]
        p = np.array([self.state.x, self.state.y])
        ab = b - a
        length = float(np.linalg.norm(ab))
        s = float(np.clip(np.dot(p - a, ab) / max(length**2, 1e-9), 0.0, 1.0)) * length
        s = min(s + self.cfg.lookahead, length)
        point = a + ab * (s / max(length, 1e-9))
        if len(self.world.obstacles) and self.kind == 0:
            along, inward = edge_obstacles(self.world, a, b)
            if len(along):
                cfg = self.cfg
                point = point + detour_offset(along, inward, np.asarray(s), cfg.detour, cfg.detour_length, DETOUR_FULL)
        return point

    def step(self) -> VehicleState:
        cfg, st, rng = self.cfg, self.state, self.rng
        dt = cfg.dt
        goal = self.world.nodes[self.target]
        if np.hypot(goal[0] - st.x, goal[1] - st.y) < cfg.lookahead * 0.6:
            self._choose_next()
        elif rng.random() < cfg.p_turn_back * dt:
            self.prev, self.target = self.target, self.prev
        if self.pause <= 0 and rng.random() < cfg.p_stop * dt:
            self.pause = float(rng.uniform(*cfg.stop_duration))
        if self.hesitate <= 0 and rng.random() < cfg.p_hesitate * dt:
            self.hesitate = float(rng.uniform(*cfg.hesitate_duration))

        aim = self._lookahead_point()
        err = _wrap(np.arctan2(aim[1] - st.y, aim[0] - st.x) - st.yaw)
        w_cmd = cfg.heading_gain * err
        v_cmd = self.cruise * max(0.25, np.cos(err))
        if self.hesitate > 0:
            v_cmd *= 0.35
            w_cmd += 0.6 * np.sin(6.0 * self.time)
            self.hesitate -= dt
        # Slow down near obstacles: probe ahead and to the sides.
        c, s = np.cos(st.yaw), np.sin(st.yaw)
        ahead = np.array([[st.x + d * c, st.y + d * s] for d in (1.0, 2.0)])
        here = np.array([st.x, st.y])
        near = self.world.blocked(ahead)
        if self.walkers is not None:
            self.walkers.step(dt, here)
            near |= self.walkers.blocks(here, ahead)
        if near[1]:
            v_cmd *= 0.5
        if near[0]:
            v_cmd *= 0.3
        if self.pause > 0:
            v_cmd, w_cmd = 0.0, 0.0
            self.pause -= dt
        # Joystick noise (Ornstein-Uhlenbeck), then the vehicle's limits.
        a = dt / cfg.noise_tau
        self.noise_v += -a * self.noise_v + cfg.speed_noise * np.sqrt(2 * a) * rng.normal()
        self.noise_w += -a * self.noise_w + cfg.turn_noise * np.sqrt(2 * a) * rng.normal()
        if v_cmd > 0:
            v_cmd = float(np.clip(v_cmd + self.noise_v, 0.0, cfg.max_speed))
            w_cmd += self.noise_w
        dv = np.clip(v_cmd - st.v, -cfg.max_decel * dt, cfg.max_accel * dt)
        v = float(np.clip(st.v + dv, 0.0, cfg.max_speed))
        w_cmd = float(np.clip(w_cmd, -cfg.max_turn_rate, cfg.max_turn_rate))
        omega = float(st.omega + np.clip(w_cmd - st.omega, -cfg.max_turn_accel * dt, cfg.max_turn_accel * dt))
        yaw = _wrap(st.yaw + omega * dt)
        nx, ny = st.x + v * np.cos(yaw) * dt, st.y + v * np.sin(yaw) * dt
        to = np.array([nx, ny])
        if self.world.blocked(to) or (self.walkers is not None and self.walkers.blocks(here, to)):
            # Never through a solid object: stay, and turn towards the path.
            v, nx, ny = 0.0, st.x, st.y
            omega = float(np.clip(cfg.heading_gain * err, -cfg.max_turn_rate, cfg.max_turn_rate))
            yaw = _wrap(st.yaw + omega * dt)
            self.blocked_steps += 1
        self.state = VehicleState(nx, ny, yaw, v, omega)
        self.time += dt
        return self.state
