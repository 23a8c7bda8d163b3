import numpy as np

from intentnav.sim.rider import Rider, RiderConfig
from intentnav.sim.world import WorldConfig, build_world

DENSE = WorldConfig(blocks_x=2, blocks_y=2, block_size=40.0, margin=10.0, seed=2, obstacle_spacing=10.0)


def test_obstacles_stand_on_the_centre_lines_and_leave_the_rest_of_the_city_alone():
    world = build_world(DENSE)
    bare = build_world(WorldConfig(**{**DENSE.__dict__, "obstacle_spacing": 0.0}))
    assert len(world.obstacles) >= 8 and len(bare.obstacles) == 0
    assert world.blocked(world.obstacles[:, :2]).all()
    # every obstacle lies on a sidewalk edge of the navigation graph (within 1 cm)
    a, b = world.nodes[world.edges[world.edge_kind == 0, 0]], world.nodes[world.edges[world.edge_kind == 0, 1]]
    p = world.obstacles[:, None, :2]
    t = np.clip(((p - a) * (b - a)).sum(-1) / ((b - a) ** 2).sum(-1), 0, 1)
    dist = np.linalg.norm(p - (a + t[..., None] * (b - a)), axis=-1).min(1)
    assert dist.max() < 0.01
    # the city around them is the same: obstacles come from their own random stream
    n = len(bare.cylinders)
    np.testing.assert_array_equal(world.cylinders[:n], bare.cylinders)
    np.testing.assert_array_equal(world.ground_label, bare.ground_label)


def test_rider_passes_around_obstacles_without_touching_them():
    world = build_world(DENSE)
    passes = 0
    for seed in range(3):
        rider = Rider(world, RiderConfig(), np.random.default_rng(seed))
        near = False
        for _ in range(int(120 / rider.cfg.dt)):
            st = rider.step()
            d = np.linalg.norm(world.obstacles[:, :2] - [st.x, st.y], axis=1).min()
            passes += bool(d < 1.5 and not near)
            near = d < 1.5
        assert rider.blocked_steps == 0
    assert passes >= 3
