"""The README's "Your own robot" example, as written there."""

import jax.numpy as jnp
import mujoco

import ebmbd
from ebmbd.envs.robots import suite_xml  # dm_control's MJCF files

spec = mujoco.MjSpec.from_file(str(suite_xml("reacher")))  # any MJCF file works
spec.worldbody.add_geom(  # an obstacle, added without editing the file
    name="post", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.025, 0.1, 0], pos=[0.041, 0.155, 0.01]
)
spec.add_sensor(  # a sensor for the cost: readings arrive in s by name
    name="tip", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_GEOM, objname="finger"
)
target = jnp.array([-0.167, 0.03])  # behind the post


def miss(s):
    return jnp.sum((s["tip"][:2] - target) ** 2)


problem = ebmbd.MujocoProblem(
    spec,
    horizon=50,
    frame_skip=2,
    stage_cost=lambda s, u: miss(s) + 0.01 * jnp.sum(u**2),
    terminal_cost=lambda s: 50 * miss(s),
    clearance=[(["arm", "hand", "finger"], "post")],  # must not touch: MuJoCo's own distance
    constraint_scale=100.0,
    cutoff=0.03,  # g in cm, measured up to 3 cm from the post
)
res = ebmbd.solve(problem, ebmbd.EBMBD(num_samples=128, num_steps=50), seed=0)
print(res.feasible, res.margin, res.states.shape, res.actions.shape)  # (51, 2) qpos, (50, 2) ctrl
