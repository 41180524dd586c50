<!--
  Cart-inverted pendulum (CIPS) of He et al., Appl. Sci. 2023, 13, 13080, Table 1.

  Interface contract (gsmpc relies on these names; docs/conventions.md §4):
    bodies   cart, pole
    joints   slider (slide along +x, damping = eta), hinge (axis 0 -1 0: theta > 0 leans the pole to -x)
    actuator force (motor on slider, gear 1, ctrlrange -100 100: ctrl is the force u in newtons)
    camera   track (on the cart, mode "track": follows the cart at a fixed offset; the video's view)
  Disturbances enter through data.xfrc_applied at the bodies' centres of mass:
    pole: (-f_m, 0, 0, 0, 0, 0)    cart: (-f_M, 0, 0, 0, 0, 0)

  The numbers here must equal gsmpc.model.params.PARAMS; tests/test_params.py reads the compiled model.
-->
<mujoco model="cips">
  <!-- inertiafromgeom="false": every body states its inertial, so the visual geoms carry no mass. -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!-- timestep 1 ms. RK4 because it treats the joint damping (the viscous friction eta) explicitly,
       as the paper's ODE does; MuJoCo's Euler integrates damping implicitly, which would make
       the plant differ from eq. 14 by O(timestep) and spoil the ODE cross-check.
       No contacts: the rail is a drawing, not a constraint. -->
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <!-- The offscreen buffer for the rendered video (gsmpc.logs.video), drawn in software (EGL or
       OSMesa on llvmpipe): no multisampling and no shadows cut a 640 x 360 frame from ~190 ms
       to ~30 ms on a loaded 2-core machine. -->
  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality offsamples="0"/>
  </visual>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <material name="rail" rgba="0.45 0.45 0.5 1"/>
    <material name="cart" rgba="0.2 0.45 0.8 1"/>
    <material name="pole" rgba="0.85 0.35 0.2 1"/>
    <material name="bob" rgba="0.9 0.75 0.2 1"/>
    <!-- A floor of 1 m squares (texuniform, texrepeat 1: the 2 x 2 checker spans 2 m): with the
         camera following the cart, the floor moving past shows the cart's motion in the video. -->
    <texture name="floor" type="2d" builtin="checker" rgb1="0.26 0.28 0.32" rgb2="0.34 0.36 0.4"
             width="64" height="64"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="1 1"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.75" rgb2="0.1 0.12 0.15"
             width="32" height="256"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 -10 10" dir="0 1 -1" directional="true" castshadow="false"/>
    <!-- The rail spans x in [-40, 80] m: room for x_d = 40 and for the transients on both sides. -->
    <geom name="rail" class="visual" type="box" size="60 0.02 0.02" pos="20 0 -0.08" material="rail"/>

    <geom name="floor" class="visual" type="plane" size="60 3 0.01" pos="20 0 -0.3" material="floor"/>

    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" damping="10"/>
      <!-- The video's camera: 3.2 m in front of the cart (-y), 0.7 m up, looking at a point 0.4 m
           above the pivot (x right, image up tilted toward +y by the view's 5.4 deg downward
           pitch). mode="track" keeps the offset in world axes, so the camera slides with the
           cart and does not turn with the pole. -->
      <camera name="track" mode="track" pos="0 -3.2 0.7" xyaxes="1 0 0 0 0.0933 0.9956" fovy="45"/>
      <!-- M = 1 kg at the cart's centre; its rotational inertia never enters (the cart only slides). -->
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" class="visual" type="box" size="0.2 0.12 0.06" material="cart"/>

      <!-- The pivot is at the cart's centre (docs/conventions.md §2: cart CoM at (x, 0), pole CoM at (x - l sin, l cos)). -->
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 -1 0"/>
        <!-- Point mass m = 1 kg at l = 0.5 m. The rotational inertia about its own centre must be
             positive for MuJoCo; 1e-10 kg m^2 changes m l^2 = 0.25 by 4e-10 (relative). -->
        <inertial pos="0 0 0.5" mass="1" diaginertia="1e-10 1e-10 1e-10"/>
        <geom name="pole" class="visual" type="capsule" fromto="0 0 0 0 0 1" size="0.02" material="pole"/>
        <geom name="bob" class="visual" type="sphere" pos="0 0 0.5" size="0.045" material="bob"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="force" joint="slider" gear="1" ctrlrange="-100 100"/>
  </actuator>
</mujoco>
