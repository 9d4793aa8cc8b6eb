"""The UVMS model (uvms.xml): physical sanity, thruster allocation, and the analytic distances."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ebmbd.envs import uvms
from ebmbd.envs.uvms import geometry, task

# Documented bound: with zero thrust the trimmed vehicle drifts less than this in 10 s.
ZERO_THRUST_DRIFT_M = 0.05


@pytest.fixture(scope="module")
def model():
    return uvms.load_model()


def _settled_data(model, seconds=10.0, tilt=None):
    d = mujoco.MjData(model)
    d.qpos[:] = uvms.initial_qpos(model)
    if tilt is not None:
        axis, angle = tilt
        d.qpos[3:7] = np.r_[np.cos(angle / 2), np.sin(angle / 2) * np.asarray(axis, float)]
    trace = []
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, d)
        trace.append(d.qpos.copy())
    return d, np.array(trace)


def test_model_structure(model):
    assert model.nu == 11 and model.nq == 10 and model.nv == 9
    np.testing.assert_allclose(model.actuator_ctrlrange[:8], [[-40.2, 51.5]] * 8)
    np.testing.assert_allclose(model.actuator_ctrlrange[8:], [[-1, 1]] * 3)
    np.testing.assert_allclose(model.jnt_range[1:4], [[0, 6.10], [0, 3.49], [0, 3.22]])
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    # Total mass 13.5 kg of the vehicle plus the arm links (1.28 kg).
    rov = model.body("rov").id
    sub = [b for b in range(model.nbody) if b == rov or model.body_rootid[b] == rov]
    assert model.body_mass[sub].sum() == pytest.approx(13.5 + 1.279, abs=1e-3)
    # Every geom is a primitive.
    assert not np.any(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)


def test_loads_in_mjx(model):
    from mujoco import mjx

    mx = mjx.put_model(model)
    assert mx.nu == 11


def test_zero_thrust_neither_sinks_nor_rises(model):
    _, trace = _settled_data(model, 10.0)
    assert np.max(np.abs(trace[:, 2])) < ZERO_THRUST_DRIFT_M
    assert np.max(np.abs(trace[:, :2])) < ZERO_THRUST_DRIFT_M


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0)])
def test_released_tilted_it_rights_itself(model, axis):
    _, trace = _settled_data(model, 20.0, tilt=(axis, 0.5))
    tilt = 2 * np.arcsin(np.clip(np.linalg.norm(trace[:, 4:6], axis=1), 0, 1))
    assert tilt[-1] < 0.1 * 0.5
    # It does not fall over on the way.
    assert np.max(tilt) < 0.55


def _wrench(model, thrusts):
    d = mujoco.MjData(model)
    d.qpos[:] = uvms.initial_qpos(model)
    d.ctrl[:8] = thrusts
    mujoco.mj_forward(model, d)
    return d.qfrc_actuator[:6].copy()  # force (world), torque (body); level vehicle: same axes


@pytest.mark.parametrize(
    "pattern,axis",
    [
        ((1, 1, -1, -1, 0, 0, 0, 0), 0),  # surge: horizontal thrusters, front pair forward
        ((1, -1, 1, -1, 0, 0, 0, 0), 1),  # sway
        ((0, 0, 0, 0, 1, 1, 1, 1), 2),  # heave: the four vertical thrusters
        ((1, -1, -1, 1, 0, 0, 0, 0), 5),  # yaw
    ],
)
def test_heavy_thruster_allocation(model, pattern, axis):
    w = _wrench(model, 20.0 * np.asarray(pattern, float))
    assert w[axis] > 10.0 if axis < 3 else w[axis] > 5.0
    others = [i for i in (0, 1, 2, 5) if i != axis]
    np.testing.assert_allclose(w[others], 0.0, atol=1e-9)


def test_quadratic_drag_close_to_fossen(model):
    """Surge, sway, heave drag at 0.5 m/s vs Fossen: 141, 217, 190 N s²/m² (10 %: the arm adds drag)."""
    fossen = (141.0, 217.0, 190.0)
    for i, k in enumerate(fossen):
        d = mujoco.MjData(model)
        d.qpos[:] = uvms.initial_qpos(model)
        d.qvel[i] = 0.5
        mujoco.mj_forward(model, d)
        force = -d.qfrc_fluid[i]
        assert force == pytest.approx(k * 0.25, rel=0.10)  # the arm links add a few %


# -- analytic distances -----------------------------------------------------------------


def _brute_segment_box(a, b, half, n=4001):
    t = np.linspace(0, 1, n)[:, None]
    x = a + t * (b - a)
    q = np.abs(x) - half
    return np.min(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0))


def test_segment_box_distance_exact_outside():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1.5, 1.5, (400, 3))
    b = rng.uniform(-1.5, 1.5, (400, 3))
    half = rng.uniform(0.05, 0.6, (400, 3))
    got = np.asarray(geometry.segment_box_distance(jnp.asarray(a), jnp.asarray(b), jnp.asarray(half)))
    ref = np.array([_brute_segment_box(a[i], b[i], half[i]) for i in range(400)])
    out = ref > 1e-3
    assert out.sum() > 100 and (~out).sum() > 20
    # Exact outside: closer than brute force (which can only overestimate) and within its resolution.
    assert np.all(got[out] <= ref[out] + 1e-5)
    np.testing.assert_allclose(got[out], ref[out], atol=2e-3)
    # Inside contact: negative.
    assert np.all(got[ref < -1e-3] < 0)


def _random_configurations(model, geo, rng, n):
    for _ in range(n):
        q = uvms.initial_qpos(model)
        q[:3] = geo.box_centre + rng.uniform(-0.7, 0.7, 3)
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        ang = rng.uniform(-1.0, 1.0)
        q[3:7] = np.r_[np.cos(ang / 2), np.sin(ang / 2) * ax]
        q[7:10] = rng.uniform(model.jnt_range[1:4, 0], model.jnt_range[1:4, 1])
        yield q


def test_clearance_matches_mj_geom_distance(model):
    """g's parts against mujoco.mj_geomDistance: hull to the box's outer shell, capsules to each wall."""
    geo = task.task_geometry(model)
    rng = np.random.default_rng(1)
    compared, penetrating = _compare_with_mujoco(model, geo, _random_configurations(model, geo, rng, 150))
    assert compared > 200 and penetrating > 20


def _compare_with_mujoco(model, geo, configurations) -> tuple[int, int]:
    """Assert each clear part's g equals mj_geomDistance; return (clear, penetrating) counts."""
    d = mujoco.MjData(model)
    clearance = jax.jit(lambda s: task.clearance(s, geo))
    compared = penetrating = 0
    for q in configurations:
        d.qpos[:] = q
        mujoco.mj_forward(model, d)
        got = np.asarray(clearance(jnp.asarray(d.sensordata[None], jnp.float32)))[0]
        for i, part in enumerate(task.CONSTRAINT_NAMES):
            obstacles = ["shell"] if part == "hull" else list(task.WALLS)
            ref = min(
                mujoco.mj_geomDistance(model, d, model.geom(part).id, model.geom(o).id, 10.0, None)
                for o in obstacles
            )
            if got[i] > 1e-4:
                assert got[i] == pytest.approx(ref, abs=1e-5), part
                compared += 1
            else:
                penetrating += 1
    return compared, penetrating


def test_box_box_distance_matches_mujoco(model):
    """The hull box against the shell at many poses, including rotated ones, to 1e-5 m."""
    geo = task.task_geometry(model)
    d = mujoco.MjData(model)
    rng = np.random.default_rng(2)
    distance = jax.jit(
        lambda c, r: geometry.box_box_distance(c, r, geo.hull_half, geo.shell_centre, geo.shell_half)
    )
    errs = []
    for q in _random_configurations(model, geo, rng, 300):
        q[:3] = geo.shell_centre + rng.normal(size=3) * 0.6
        d.qpos[:] = q
        mujoco.mj_forward(model, d)
        ref = mujoco.mj_geomDistance(model, d, model.geom("hull").id, model.geom("shell").id, 10.0, None)
        got = float(
            distance(jnp.asarray(d.geom("hull").xpos), jnp.asarray(d.geom("hull").xmat.reshape(3, 3)))
        )
        if ref > 1e-4:
            errs.append(abs(got - ref))
        else:
            assert got < 1e-4
    assert len(errs) > 100
    assert max(errs) < 1e-5


def test_task_is_feasible_and_start_is_clear(model):
    """x_0 is collision free and far from the target; a known pose puts the wrist inside with clearance."""
    geo = task.task_geometry(model)
    d = mujoco.MjData(model)
    d.qpos[:] = uvms.initial_qpos(model)
    mujoco.mj_forward(model, d)
    s = jnp.asarray(d.sensordata[None], jnp.float64)
    assert float(jnp.min(task.clearance(s, geo))) > 0.1
    assert np.linalg.norm(d.site("wrist").xpos - geo.target) > 0.4
    assert not bool(task.wrist_inside(s, geo)[0])
    # A goal pose found by random search over the analytic g: the vehicle in front of the
    # window, the arm stretched through it; 3.8 cm of clearance, so feasible but tight.
    q = np.array([0.327, 0.13, -0.04, 0.995, 0.004, -0.042, 0.088, 3.167, 1.43, 2.712])
    q[3:7] /= np.linalg.norm(q[3:7])
    d.qpos[:] = q
    mujoco.mj_forward(model, d)
    s = jnp.asarray(d.sensordata[None], jnp.float64)
    assert np.linalg.norm(d.site("wrist").xpos - geo.target) < 2e-3
    assert bool(task.wrist_inside(s, geo)[0])
    assert 0.03 < float(jnp.min(task.clearance(s, geo))) < 0.045


def test_capsule_against_all_walls_is_the_minimum_over_walls(model):
    """The unrolled per-wall pass equals the minimum of per-wall capsule distances, penetrating ones too."""
    geo = task.task_geometry(model)
    rng = np.random.default_rng(3)
    centre = geo.box_centre + rng.uniform(-0.35, 0.35, (500, 3))
    axis = rng.normal(size=(500, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    hl, r = float(geo.capsule_half_length[2]), float(geo.capsule_radius[2])
    c, a = jnp.asarray(centre, jnp.float32), jnp.asarray(axis, jnp.float32)
    got = geometry.capsule_boxes_distance(
        [c[:, i] for i in range(3)], [a[:, i] for i in range(3)], hl, r, geo.wall_centre, geo.wall_half
    )
    per_wall = [
        geometry.capsule_box_distance(c, a, hl, r, jnp.asarray(bc, jnp.float32), jnp.asarray(bh, jnp.float32))
        for bc, bh in zip(geo.wall_centre, geo.wall_half, strict=True)
    ]
    ref = np.min(np.stack([np.asarray(d) for d in per_wall]), axis=0)
    assert (ref < 0).sum() > 50 and (ref > 0).sum() > 50  # both penetrating and clear capsules
    np.testing.assert_allclose(np.asarray(got), ref, atol=1e-6)


def test_penetration_depth_points_to_the_way_out():
    """A link through a thin plate: minus the distance to slide out past the nearest edge."""
    half = jnp.array([0.01, 0.075, 0.05])
    for y0, expected in ((0.05, -0.025), (0.02, -0.05), (0.0, -0.05)):
        a = jnp.array([-0.2, y0, 0.0])
        b = jnp.array([0.2, y0, 0.0])
        assert float(geometry.segment_box_distance(a, b, half)) == pytest.approx(expected, abs=1e-6)
    # Deeper along y is more negative until the z extent (0.05) is the shorter way out.
    ys = np.linspace(0.074, 0.0, 20)
    vals = [
        float(geometry.segment_box_distance(jnp.array([-0.2, y, 0.0]), jnp.array([0.2, y, 0.0]), half))
        for y in ys
    ]
    assert np.all(np.diff(vals) <= 1e-7)
    # Continuous at contact: just outside and just inside are both near 0.
    out = float(
        geometry.segment_box_distance(jnp.array([-0.2, 0.0751, 0.0]), jnp.array([0.2, 0.0751, 0.0]), half)
    )
    assert 0 < out < 2e-4


def test_window_is_the_documented_0_14_by_0_14_m_and_the_front_face_has_no_gaps(model):
    g = {n: (model.geom(n).pos.copy(), model.geom(n).size.copy()) for n in task.WALLS}
    (pl, sl), (pr, sr) = g["front_left"], g["front_right"]
    (pt, st), (pb, sb) = g["front_top"], g["front_bottom"]
    width = (pl[1] - sl[1]) - (pr[1] + sr[1])
    height = (pt[2] - st[2]) - (pb[2] + sb[2])
    assert width == pytest.approx(0.14, abs=1e-9) and height == pytest.approx(0.14, abs=1e-9)
    # the side pieces span exactly the window's height, so the face is closed around the window
    assert sl[2] == pytest.approx(height / 2) and sr[2] == pytest.approx(height / 2)
    # and the top and bottom pieces reach the shell's top and bottom
    shell_half = model.geom("shell").size
    assert pt[2] + st[2] == pytest.approx(shell_half[2]) and pb[2] - sb[2] == pytest.approx(-shell_half[2])


LAYOUTS = [
    uvms.BoxLayout(shift=(0.1, -0.15, 0.05)),
    uvms.BoxLayout(window=0.2),
    uvms.BoxLayout(window=0.1, quarter_turns=1),
]


def test_default_layout_is_the_xml_box(model):
    same = uvms.load_model(layout=uvms.BoxLayout())
    for n in (*task.WALLS, "shell"):
        np.testing.assert_allclose(same.geom(n).pos, model.geom(n).pos, atol=1e-12)
        np.testing.assert_allclose(same.geom(n).size, model.geom(n).size, atol=1e-12)
    a, b = task.task_geometry(model), task.task_geometry(same)
    np.testing.assert_allclose(a.box_inner_half, b.box_inner_half, atol=1e-12)
    np.testing.assert_allclose(a.target, b.target, atol=1e-12)


@pytest.mark.parametrize("layout", LAYOUTS, ids=["moved", "window-0.2", "turned-window-0.1"])
def test_box_layouts_keep_the_clearance_exact_and_the_window_open(layout):
    """A moved, resized or turned box: g still equals mj_geomDistance, and the window has its size."""
    m = uvms.load_model(layout=layout)
    geo = task.task_geometry(m)
    np.testing.assert_allclose(geo.box_inner_half, [0.2, 0.2, 0.15], atol=1e-9)
    assert np.linalg.norm(geo.target - geo.box_centre) == pytest.approx(0.14, abs=1e-9)
    compared, _ = _compare_with_mujoco(m, geo, _random_configurations(m, geo, np.random.default_rng(2), 40))
    assert compared > 50
    # A point moving from the target straight out through the window's centre touches no wall.
    out = (geo.target - geo.box_centre) / np.linalg.norm(geo.target - geo.box_centre)
    ts = np.linspace(0.0, 0.2, 201)[:, None]
    pts = jnp.asarray(geo.target + ts * out, jnp.float32)
    walls = [geometry.box_sdf(pts - jnp.asarray(c, jnp.float32), jnp.asarray(h, jnp.float32)) for c, h in
             zip(geo.wall_centre, geo.wall_half, strict=True)]  # fmt: skip
    assert float(jnp.min(jnp.stack(walls))) == pytest.approx(layout.window / 2, abs=1e-6)


def test_bad_layouts_are_named():
    with pytest.raises(ValueError, match="window"):
        uvms.BoxLayout(window=0.5)
    with pytest.raises(ValueError, match="shift"):
        uvms.BoxLayout(shift=(0.0, 1.0))
    with pytest.raises(TypeError, match="BoxLayout"):
        uvms.load_model(layout={"window": 0.2})
