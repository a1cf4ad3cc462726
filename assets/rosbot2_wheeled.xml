<!-- Husarion ROSbot 2, wheeled drive (mjx_env/wheeled_drive.py): the chassis
     on a free joint, four driven wheels, two per side (skid steer), torque-
     and speed-limited velocity servos, a floor with friction. Same names as
     rosbot2.xml (body "robot", geom "footprint", sites "lidar", "ir_fl",
     "ir_fr", "ir_rl", "ir_rr"), same footprint radius and mounts.
     docs/wheeled.md has the reasons and the measurements.

     Frame: the body frame of "robot" lies ON THE FLOOR under the centre of
     the four wheels (x forward, y left, z up); body pos z = 0 rests the wheels
     on the floor.

     Numbers (Husarion ROSbot 2 data sheet: 200 x 235 x 220 mm, ~2.8 kg;
     wheels r 0.0425 m, track 0.192 m, wheelbase 0.106 m):
       chassis  2.6 kg, centre of mass at (0, 0, 0.07) (the battery sits low);
                inertia of a uniform 235 x 200 x 150 mm box of 2.6 kg
       wheels   4 x 0.05 kg, inertia 4.5e-5 about the axle (0.5 m r^2);
                total mass 2.8 kg
       motors   12 V DC gear motors (1:34): stall torque taken as 1.0 N m per
                wheel (an assumption of the order of such gear motors; tracking
                needs < 0.3 N m, so it matters only against obstacles);
                speed limit 23.5 rad/s = v_max / r = 1.0 / 0.0425 (covers
                w_max = 3 rad/s too: 3 * 0.127 / 0.0425 = 9 rad/s with the
                effective track); armature 3e-3 kg m^2 (reflected rotor inertia
                through 1:34, assumed: ~2.6e-6 kg m^2 rotor); kv 0.85 N m s/rad,
                about 2 (armature + wheel + m r^2 / 4) / dt: half the speed error
                under the skid-steer scrub torque, no overshoot
       floor    friction 1.0, condim 3

     Skid steer: turning drags the wheels sideways. With isotropic friction
     and equal loads a body whose sides run at +-w_c T/2 turns at
     w = w_c b^2 / (a^2 + b^2) (a, b half wheelbase and half track), 0.77 w_c
     here; mjx_env/wheeled_drive.py maps (v, w) to side speeds with the
     effective track track_factor * T (custom numeric below; ROS
     diff_drive_controller's wheel_separation_multiplier).

     Collision bits as in turtlebot3_burger_wheeled.xml: footprint contype 1
     (obstacles), floor contype 2, wheels conaffinity 2; wheels are spheres.
     Footprint: sphere of the footprint radius 0.03 m above the floor (the
     2D footprint test, see the TurtleBot3 asset), priority 1, condim 3 with
     friction 0.5 (a plastic bumper on a wall): the elliptic cone needs
     condim >= 3 in MJX, and a frictionless contact let the robot climb and
     flip over at a wall.

     Options: elliptic cone with impratio 0.02. With a pyramidal cone, or an
     elliptic one with impratio >= 0.05, the sideways sliding of skid steer
     made MuJoCo's soft friction push the robot off the floor every few steps:
     the turn rate chattered at 20-50 % of the command (C MuJoCo, dt 0.01 and
     0.001 alike). wheeled_drive.py enforces integrator, solver, iterations,
     gravity and the timestep and keeps cone and impratio from here. -->
<mujoco model="rosbot2_wheeled">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="0.02" solver="Newton" iterations="6" ls_iterations="8"/>
  <asset>
    <material name="rosbot_body" rgba="0.8 0.1 0.1 1"/>
    <material name="rosbot_lidar" rgba="0.1 0.1 0.1 1"/>
    <material name="rosbot_wheel" rgba="0.15 0.15 0.15 1"/>
    <material name="ground" rgba="0.85 0.85 0.85 1"/>
  </asset>
  <default>
    <default class="wheel">
      <geom type="sphere" size="0.0425" contype="0" conaffinity="2" condim="3"
            friction="1.0 0.005 0.0001" group="3" rgba="0 0 1 0.3"/>
      <joint type="hinge" axis="0 1 0" damping="0" armature="0.003"/>
    </default>
    <default class="wheel_visual">
      <geom type="cylinder" contype="0" conaffinity="0" group="1" material="rosbot_wheel"
            size="0.0425 0.0125" euler="1.5707963 0 0"/>
    </default>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 0.05" contype="2" conaffinity="0" condim="3"
          friction="1.0 0.005 0.0001" material="ground"/>
    <body name="robot">
      <freejoint name="base"/>
      <inertial pos="0 0 0.07" mass="2.6" diaginertia="0.0135 0.0168 0.0206"/>
      <geom name="footprint" type="sphere" size="0.12" pos="0 0 0.03"
            contype="1" conaffinity="0" condim="3" priority="1" friction="0.5 0 0"
            group="3" rgba="1 0 0 0.2"/>
      <geom name="body_visual" type="box" size="0.1175 0.07 0.06" pos="0 0 0.1"
            contype="0" conaffinity="0" group="1" material="rosbot_body"/>
      <geom name="lidar_visual" type="cylinder" size="0.035 0.02" pos="0 0 0.2"
            contype="0" conaffinity="0" group="1" material="rosbot_lidar"/>
      <site name="lidar" pos="0 0 0.2"/>
      <site name="ir_fl" pos="0.11 0.05 0.03" euler="0 0 0.13"/>
      <site name="ir_fr" pos="0.11 -0.05 0.03" euler="0 0 -0.13"/>
      <site name="ir_rl" pos="-0.11 0.05 0.03" euler="0 0 3.0116"/>
      <site name="ir_rr" pos="-0.11 -0.05 0.03" euler="0 0 -3.0116"/>
      <body name="wheel_fl" pos="0.053 0.096 0.0425">
        <joint name="wheel_fl" class="wheel"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="2.5e-5 4.5e-5 2.5e-5"/>
        <geom name="wheel_fl" class="wheel"/>
        <geom name="wheel_fl_visual" class="wheel_visual"/>
      </body>
      <body name="wheel_rl" pos="-0.053 0.096 0.0425">
        <joint name="wheel_rl" class="wheel"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="2.5e-5 4.5e-5 2.5e-5"/>
        <geom name="wheel_rl" class="wheel"/>
        <geom name="wheel_rl_visual" class="wheel_visual"/>
      </body>
      <body name="wheel_fr" pos="0.053 -0.096 0.0425">
        <joint name="wheel_fr" class="wheel"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="2.5e-5 4.5e-5 2.5e-5"/>
        <geom name="wheel_fr" class="wheel"/>
        <geom name="wheel_fr_visual" class="wheel_visual"/>
      </body>
      <body name="wheel_rr" pos="-0.053 -0.096 0.0425">
        <joint name="wheel_rr" class="wheel"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="2.5e-5 4.5e-5 2.5e-5"/>
        <geom name="wheel_rr" class="wheel"/>
        <geom name="wheel_rr_visual" class="wheel_visual"/>
      </body>
    </body>
  </worldbody>
  <custom>
    <!-- effective track / track for the command mapping and odometry: the
         skid-steer factor 1 + (wheelbase / track)^2 = 1.305, times 1.0124,
         the turn-rate shortfall measured on this model (mean of 4 commands) -->
    <numeric name="track_factor" data="1.321"/>
  </custom>
  <actuator>
    <velocity name="wheel_fl" joint="wheel_fl" kv="0.85" ctrlrange="-23.5 23.5" forcerange="-1.0 1.0"/>
    <velocity name="wheel_rl" joint="wheel_rl" kv="0.85" ctrlrange="-23.5 23.5" forcerange="-1.0 1.0"/>
    <velocity name="wheel_fr" joint="wheel_fr" kv="0.85" ctrlrange="-23.5 23.5" forcerange="-1.0 1.0"/>
    <velocity name="wheel_rr" joint="wheel_rr" kv="0.85" ctrlrange="-23.5 23.5" forcerange="-1.0 1.0"/>
  </actuator>
</mujoco>
