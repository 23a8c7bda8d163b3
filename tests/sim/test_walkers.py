import numpy as np

from intentnav.geometry.camera import look_at
from intentnav.sim.renderer import CameraConfig, render
from intentnav.sim.rider import DETOUR_FULL, Rider, RiderConfig
from intentnav.sim.walkers import PAD, WalkerConfig, Walkers
from intentnav.sim.world import ID, WorldConfig, build_world

CITY = WorldConfig(blocks_x=2, blocks_y=2, block_size=40.0, margin=10.0, seed=2, obstacle_spacing=15.0)
RIDER = RiderConfig()
DETOUR = (RIDER.detour, RIDER.detour_length, DETOUR_FULL)


def _edge_distance(world, xy):
    a, b = world.nodes[world.edges[:, 0]], world.nodes[world.edges[:, 1]]
    p = xy[:, None, :]
    t = np.clip(((p - a) * (b - a)).sum(-1) / ((b - a) ** 2).sum(-1), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * (b - a)), axis=-1).min(1)


def test_walkers_walk_the_graph_at_their_speeds_and_same_seed_same_walkers():
    world = build_world(CITY)
    cfg = WalkerConfig(walkers=5.0)
    w = Walkers(world, cfg, np.random.default_rng(7), DETOUR)
    again = Walkers(world, cfg, np.random.default_rng(7), DETOUR)
    assert len(w) > 10
    far = np.array([1e4, 1e4])  # no chair nearby: nobody steps aside
    start, prev = w.xy.copy(), w.xy.copy()
    for _ in range(int(90 / 0.05)):
        w.step(0.05, far)
        again.step(0.05, far)
        step = np.linalg.norm(w.xy - prev, axis=1)
        # at most the walking speed plus the detour's bend (1 m sideways over 2.5 m)
        assert (step <= w.speed * 0.05 * 1.5 + 1e-9).all()
        assert _edge_distance(world, w.xy).max() <= RIDER.detour + 1e-6
        prev = w.xy.copy()
    np.testing.assert_array_equal(w.xy, again.xy)
    assert np.linalg.norm(w.xy - start, axis=1).min() > 0  # everybody moved
    assert world.blocked(w.xy).mean() < 0.2  # on the free centre lines, bent around obstacles


def _one_walker_ahead(world, rider, speed: float, ahead: float) -> Walkers:
    w = Walkers(world, WalkerConfig(walkers=1.0), np.random.default_rng(0), DETOUR)
    for name in ("prev", "target", "s", "along", "inward", "speed", "lateral", "radius", "height", "color", "xy"):
        setattr(w, name, getattr(w, name)[:1].copy())
    w._enter(0, rider.prev, rider.target)
    w.s[:] = ahead
    w.speed[:] = speed
    w.step(0.0, np.array([rider.state.x, rider.state.y]))
    return w


def test_the_chair_follows_a_slower_walker_and_never_drives_into_one():
    world = build_world(WorldConfig(**{**CITY.__dict__, "obstacle_spacing": 0.0}))
    cfg = RiderConfig(p_stop=0.0, p_hesitate=0.0, p_turn_back=0.0, cruise=(2.0, 2.0))
    rider = next(r for seed in range(20) if (r := Rider(world, cfg, np.random.default_rng(seed))).kind == 0)
    w = _one_walker_ahead(world, rider, speed=0.8, ahead=5.0)
    rider.walkers = w
    reach = w.radius[0] + PAD
    xy = []
    for _ in range(int(15 / cfg.dt)):
        here = np.array([rider.state.x, rider.state.y])
        st = rider.step()
        d_old, d_new = np.linalg.norm(here - w.xy[0]), np.linalg.norm([st.x - w.xy[0, 0], st.y - w.xy[0, 1]])
        assert not (d_new < reach and d_new < d_old - 1e-12)  # never closer once within reach
        xy.append((st.x, st.y, np.linalg.norm([st.x - w.xy[0, 0], st.y - w.xy[0, 1]])))
    xy = np.asarray(xy)
    last = xy[-int(8 / cfg.dt) :]
    speed = np.linalg.norm(last[-1, :2] - last[0, :2]) / 8.0
    assert 0.5 < speed < 0.9  # it cruises at 2 m/s alone; behind the walker, the walker's 0.8
    assert last[:, 2].max() < 3.0 and last[:, 2].min() >= reach - 0.05  # close behind, not through


def test_walkers_are_drawn_as_people_and_leave_the_city_alone():
    world = build_world(CITY)
    w = Walkers(world, WalkerConfig(walkers=5.0), np.random.default_rng(1), DETOUR)
    drawn = w.drawn_into(world)
    assert len(drawn.cylinders) == len(world.cylinders) + len(w)
    assert len(build_world(CITY).cylinders) == len(world.cylinders)  # the world itself is untouched
    x, y = w.xy[0]
    R, t = look_at([x - 4.0, y, 1.2], 0.0, 0.1)
    cam = CameraConfig(width=64, height=48)
    with_people, without = render(drawn, R, t, cam), render(world, R, t, cam)
    centre = with_people.label[:, 28:36]
    assert (centre == ID["person"]).mean() > 0.2
    assert (with_people.label == ID["person"]).sum() > (without.label == ID["person"]).sum()
    nobody = Walkers(world, WalkerConfig(walkers=0.0), np.random.default_rng(1), DETOUR)
    assert len(nobody) == 0 and nobody.drawn_into(world) is world
