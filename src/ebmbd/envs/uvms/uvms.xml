<!--
  BlueROV2 Heavy with a Reach Alpha 5 arm (joints E, D, C) and a hollow box with a window.
  Built from published figures (see docs in ebmbd/envs/uvms/__init__.py and shared/reference/uvms.md).
  Axes: x forward, y left, z up; the origin is the vehicle's centre of gravity.

  Modelling choices (all MJX-compatible):
  * Euler integrator, 0.03 s timestep: MJX supports fluid drag only with Euler or RK4.
  * Buoyancy: the jointless body `cob`, 0.01 m above the CG, carries gravcomp so that its net upward
    force equals the weight of the vehicle (neutral trim, as operators ballast the vehicle); the arm
    links have gravcomp=1 (neutral in water). The offset gives the righting moment.
  * Drag: the body-level inertia-box fluid model (density 1000, viscosity 0.0009). The vehicle's own
    inertia box plus the near-massless `drag_proxy` box (0.635 x 0.340 x 0.542 m) give quadratic
    damping coefficients of about 140, 217, 190 N s^2/m^2 in surge, sway and heave (Fossen: 141, 217, 190).
    Added mass and linear damping are not modelled.
  * Contacts are disabled: the box is an obstacle for the constraint g (computed analytically,
    ebmbd.envs.uvms.geometry), not a physical contact; a trajectory with g < 0 is infeasible.
-->
<mujoco model="bluerov2_heavy_alpha5">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.03" integrator="Euler" density="1000" viscosity="0.0009" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0"/>
    <joint damping="0.5" armature="0.05"/>
    <default class="thruster">
      <site type="cylinder" size="0.04 0.025" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="wall">
      <geom type="box" rgba="0.85 0.55 0.2 0.55"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.1 0.25 0.35" rgb2="0.15 0.3 0.4" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="6 6"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -1.2" size="4 4 0.1" material="grid"/>

    <!-- The vehicle. Total mass 13.5 kg, inertia diag(0.26, 0.23, 0.37) kg m^2 about the CG. -->
    <body name="rov" pos="0 0 0">
      <freejoint name="rov"/>
      <inertial pos="0 0 -0.0000371" mass="13.45" diaginertia="0.26 0.23 0.37"/>
      <geom name="hull" type="box" size="0.2285 0.2875 0.127" rgba="0.2 0.35 0.8 0.6"/>
      <geom name="tube" type="capsule" fromto="-0.17 0 0.05 0.17 0 0.05" size="0.05" rgba="0.8 0.8 0.85 1" group="1"/>
      <site name="thr1" class="thruster" pos="0.156 -0.111 -0.085" zaxis="0.707 0.707 0"/>
      <site name="thr2" class="thruster" pos="0.156 0.111 -0.085" zaxis="0.707 -0.707 0"/>
      <site name="thr3" class="thruster" pos="-0.156 -0.111 -0.085" zaxis="-0.707 0.707 0"/>
      <site name="thr4" class="thruster" pos="-0.156 0.111 -0.085" zaxis="-0.707 -0.707 0"/>
      <site name="thr5" class="thruster" pos="0.12 -0.218 0" zaxis="0 0 1"/>
      <site name="thr6" class="thruster" pos="0.12 0.218 0" zaxis="0 0 1"/>
      <site name="thr7" class="thruster" pos="-0.12 -0.218 0" zaxis="0 0 1"/>
      <site name="thr8" class="thruster" pos="-0.12 0.218 0" zaxis="0 0 1"/>

      <!-- Centre of buoyancy: net upward force (270 - 1) * 0.05 kg * g = 13.45 kg * g. -->
      <body name="cob" pos="0 0 0.01" gravcomp="270">
        <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
      </body>
      <!-- Drag proxy: inertia box 0.635 x 0.340 x 0.542 m, mass 1 g (I = m (b^2 + c^2) / 12, ...). -->
      <body name="drag_proxy" pos="0 0 0" gravcomp="1">
        <inertial pos="0 0 0" mass="0.001" diaginertia="3.41117e-5 5.80834e-5 4.32354e-5"/>
      </body>

      <!-- Reach Alpha 5, mounted at the front under the hull, rolled by pi (E axis points down). -->
      <body name="arm_base" pos="0.14 0 -0.12" quat="0 1 0 0" gravcomp="1">
        <inertial pos="0 0 0.075" mass="0.341" diaginertia="7e-4 7e-4 7e-5"/>
        <geom name="housing" type="capsule" fromto="0 0 0.0 0 0 0.15" size="0.02" rgba="0.1 0.1 0.1 1"/>
        <body name="link_e" pos="0 0 0.164" gravcomp="1">
          <joint name="E" type="hinge" axis="0 0 1" range="0 6.10"/>
          <inertial pos="0 0 0.02" mass="0.194" diaginertia="1e-4 1e-4 5e-5"/>
          <geom name="link_e" type="capsule" fromto="0 0 0 -0.02 0 0.033" size="0.02" rgba="0.15 0.15 0.15 1" group="1"/>
          <body name="upper_arm" pos="-0.02 0 0.033" gravcomp="1">
            <joint name="D" type="hinge" axis="0 1 0" range="0 3.49"/>
            <inertial pos="-0.02 0 -0.073" mass="0.429" diaginertia="9e-4 9e-4 8e-5"/>
            <geom name="upper_arm" type="capsule" fromto="0 0 0 -0.04 0 -0.1453" size="0.02" rgba="0.1 0.1 0.1 1"/>
            <body name="forearm" pos="-0.04 0 -0.1453" quat="0 0 0 1" gravcomp="1">
              <joint name="C" type="hinge" axis="0 1 0" range="0 3.22"/>
              <inertial pos="0.01 0 0.07" mass="0.315" diaginertia="6e-4 6e-4 5e-5"/>
              <geom name="forearm" type="capsule" fromto="0 0 0 0.02 0 0.18" size="0.02" rgba="0.1 0.1 0.1 1"/>
              <site name="wrist" pos="0.02 0 0.1" size="0.012" rgba="1 0.2 0.2 1"/>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- The hollow box: 0.40 x 0.40 x 0.30 m inside, 0.02 m walls, a 0.14 x 0.14 m window in the -x face.
         The target is 0.08 m behind the window's outer face (0.06 m inside the box). uvms.md suggests about
         0.12 m; at 0.12 m the elbow sits in the window and random search finds a third as many
         collision-free goal poses, too few for the sampling budget we can afford on 2 CPU cores. -->
    <body name="box" pos="0.9 0.2 -0.35">
      <geom name="wall_back" class="wall" pos="0.21 0 0" size="0.01 0.22 0.17"/>
      <geom name="wall_left" class="wall" pos="0 0.21 0" size="0.20 0.01 0.17"/>
      <geom name="wall_right" class="wall" pos="0 -0.21 0" size="0.20 0.01 0.17"/>
      <geom name="wall_top" class="wall" pos="0 0 0.16" size="0.20 0.20 0.01"/>
      <geom name="wall_bottom" class="wall" pos="0 0 -0.16" size="0.20 0.20 0.01"/>
      <geom name="front_top" class="wall" pos="-0.21 0 0.12" size="0.01 0.22 0.05"/>
      <geom name="front_bottom" class="wall" pos="-0.21 0 -0.12" size="0.01 0.22 0.05"/>
      <geom name="front_left" class="wall" pos="-0.21 0.145 0" size="0.01 0.075 0.07"/>
      <geom name="front_right" class="wall" pos="-0.21 -0.145 0" size="0.01 0.075 0.07"/>
      <geom name="shell" type="box" size="0.22 0.22 0.17" group="3" rgba="1 1 1 0.05"/>
      <site name="target" pos="-0.14 0 0" size="0.015" rgba="0.1 0.9 0.2 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="thr1" site="thr1" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <motor name="thr2" site="thr2" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <motor name="thr3" site="thr3" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <motor name="thr4" site="thr4" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <motor name="thr5" site="thr5" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <motor name="thr6" site="thr6" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <motor name="thr7" site="thr7" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <motor name="thr8" site="thr8" gear="0 0 1 0 0 0" ctrlrange="-40.2 51.5"/>
    <velocity name="E" joint="E" kv="1.0" ctrlrange="-1 1" forcerange="-9 9"/>
    <velocity name="D" joint="D" kv="1.0" ctrlrange="-1 1" forcerange="-9 9"/>
    <velocity name="C" joint="C" kv="1.0" ctrlrange="-1 1" forcerange="-9 9"/>
  </actuator>

  <sensor>
    <framepos name="wrist_pos" objtype="site" objname="wrist"/>
    <framepos name="hull_pos" objtype="geom" objname="hull"/>
    <framequat name="hull_quat" objtype="geom" objname="hull"/>
    <framepos name="housing_pos" objtype="geom" objname="housing"/>
    <framezaxis name="housing_axis" objtype="geom" objname="housing"/>
    <framepos name="upper_arm_pos" objtype="geom" objname="upper_arm"/>
    <framezaxis name="upper_arm_axis" objtype="geom" objname="upper_arm"/>
    <framepos name="forearm_pos" objtype="geom" objname="forearm"/>
    <framezaxis name="forearm_axis" objtype="geom" objname="forearm"/>
  </sensor>
</mujoco>
