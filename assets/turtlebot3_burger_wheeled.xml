<!-- TurtleBot3 Burger, wheeled drive (mjx_env/wheeled_drive.py): the chassis
     on a free joint, two driven wheels (torque- and speed-limited velocity
     servos), a rear ball caster, a floor with friction. Same names as
     turtlebot3_burger.xml (body "robot", geom "footprint", site "lidar"),
     same footprint radius and lidar mount. docs/wheeled.md has the reasons
     and the measurements.

     Frame: the body frame of "robot" lies ON THE FLOOR under the midpoint of
     the wheel axle (x forward, y left, z up): the sites sit where the
     kinematic asset has them, and body pos z = 0 rests the wheels on the floor.

     Numbers (ROBOTIS turtlebot3_description, turtlebot3_burger.urdf):
       chassis  base_link 0.826 kg + LDS-01 0.114 kg + caster 0.005 kg = 0.945 kg;
                centre of mass at the 140 mm chassis cube's centre (-0.032, 0, 0.08)
                (the URDF puts its inertial at the link origin, a placeholder);
                inertia: the URDF's base_link (2.2e-3, 2.1e-3, 2.0e-3) plus the
                lidar 0.09 m above the COM
       wheels   r 0.033 m, separation 0.160 m, 0.0285 kg each, inertia 2.07e-5
                about the axle, 1.12e-5 across (URDF); total mass 1.002 kg
       caster   rear ball at x = -0.081 (URDF caster_back_joint), radius 0.01,
                frictionless (condim 1): a ball caster rolls freely every way
       motors   Dynamixel XL430-W250-T: stall torque 1.4 N m at 11.1 V
                (forcerange); speed limit 6.9 rad/s = max(v_max, w_max L/2) / r
                = max(0.22, 2.84 * 0.08) / 0.033, so both data-sheet extremes
                are reachable (ctrlrange); armature 3e-3 kg m^2, the gearbox's
                (258.5:1) reflected rotor inertia (assumed: ~4.5e-8 kg m^2 rotor);
                servo gain kv 0.35 N m s/rad = (armature + wheel + m r^2 / 2) / dt,
                a one-step servo on the floor (twice that gain made the speed
                overshoot 30 % and the chassis rock in C MuJoCo)
       floor    friction 1.0 (rubber tyre on a hard floor), condim 3

     Collision bits: footprint contype 1 (obstacles have conaffinity 1, see
     mjcf.py); floor contype 2 conaffinity 0; wheels and caster contype 0
     conaffinity 2. The only pairs are footprint-obstacle and wheel/caster-
     floor. Wheels are spheres (sphere-plane pairs; MJX has no cheap cylinder
     pairs), touching the floor right under the axle.

     Footprint: a sphere of the footprint radius, frictionless (condim 1,
     priority 1 so the obstacles' friction does not mix in), centred 0.03 m
     above the floor. Its equator is the footprint disc and the obstacle
     proxies span z = -0.4 .. 0.6, so the contact is the 2D footprint test as
     with the kinematic asset's sphere at 0.1. Low, because a frictionless
     point contact 0.1 m up lets the wheels' traction against a wall pitch
     the robot backwards (the ROSbot flipped over in 2 s at 1 m/s).

     Options: the same as mjx_env/wheeled_drive.py sets (it enforces integrator,
     solver, iterations, gravity and the timestep, and keeps cone and impratio
     from here). Pyramidal cone: with one wheel per side nothing slides
     sideways, and it allows the condim-1 (frictionless) footprint and caster
     contacts, which MJX's elliptic cone does not. -->
<mujoco model="turtlebot3_burger_wheeled">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.01" gravity="0 0 -9.81" integrator="implicitfast" cone="pyramidal"
          impratio="1" solver="Newton" iterations="6" ls_iterations="8"/>
  <asset>
    <material name="tb3_body" rgba="0.25 0.25 0.25 1"/>
    <material name="tb3_lidar" rgba="0.1 0.1 0.1 1"/>
    <material name="tb3_wheel" rgba="0.15 0.15 0.15 1"/>
    <material name="ground" rgba="0.85 0.85 0.85 1"/>
  </asset>
  <default>
    <default class="wheel">
      <geom type="sphere" contype="0" conaffinity="2" condim="3" friction="1.0 0.005 0.0001"
            group="3" rgba="0 0 1 0.3"/>
      <joint type="hinge" axis="0 1 0" damping="0" armature="0.003"/>
    </default>
    <default class="wheel_visual">
      <geom type="cylinder" contype="0" conaffinity="0" group="1" material="tb3_wheel"
            size="0.033 0.009" euler="1.5707963 0 0"/>
    </default>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 0.05" contype="2" conaffinity="0" condim="3"
          friction="1.0 0.005 0.0001" material="ground"/>
    <body name="robot">
      <freejoint name="base"/>
      <inertial pos="-0.032 0 0.08" mass="0.945" diaginertia="0.0031 0.0030 0.0020"/>
      <geom name="footprint" type="sphere" size="0.105" pos="0 0 0.03"
            contype="1" conaffinity="0" condim="1" priority="1" friction="0 0 0"
            group="3" rgba="1 0 0 0.2"/>
      <geom name="body_visual" type="cylinder" size="0.07 0.07" pos="-0.032 0 0.1"
            contype="0" conaffinity="0" group="1" material="tb3_body"/>
      <geom name="lidar_visual" type="cylinder" size="0.035 0.02" pos="-0.032 0 0.172"
            contype="0" conaffinity="0" group="1" material="tb3_lidar"/>
      <geom name="caster" type="sphere" size="0.01" pos="-0.081 0 0.01"
            contype="0" conaffinity="2" condim="1" priority="1" friction="0 0 0"
            group="3" rgba="0 0 1 0.3"/>
      <site name="lidar" pos="-0.032 0 0.172"/>
      <body name="wheel_left" pos="0 0.08 0.033">
        <joint name="wheel_left" class="wheel"/>
        <inertial pos="0 0 0" mass="0.0285" diaginertia="1.12e-5 2.07e-5 1.12e-5"/>
        <geom name="wheel_left" class="wheel" size="0.033"/>
        <geom name="wheel_left_visual" class="wheel_visual"/>
      </body>
      <body name="wheel_right" pos="0 -0.08 0.033">
        <joint name="wheel_right" class="wheel"/>
        <inertial pos="0 0 0" mass="0.0285" diaginertia="1.12e-5 2.07e-5 1.12e-5"/>
        <geom name="wheel_right" class="wheel" size="0.033"/>
        <geom name="wheel_right_visual" class="wheel_visual"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="0.35" ctrlrange="-6.9 6.9"
              forcerange="-1.4 1.4"/>
    <velocity name="wheel_right" joint="wheel_right" kv="0.35" ctrlrange="-6.9 6.9"
              forcerange="-1.4 1.4"/>
  </actuator>
</mujoco>
