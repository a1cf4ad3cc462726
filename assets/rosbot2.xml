<!-- Husarion ROSbot 2, kinematic drive. Body 200 x 235 mm (footprint disc
     radius 0.12 m as in the project spec), RPLIDAR at z = 0.20 m, four VL53L0X
     ToF range sensors 0.03 m above the floor: FL, FR at the front corners
     looking forward, RL, RR at the rear corners looking backward. -->
<mujoco model="rosbot2">
  <compiler angle="radian"/>
  <asset>
    <material name="rosbot_body" rgba="0.8 0.1 0.1 1"/>
    <material name="rosbot_lidar" rgba="0.1 0.1 0.1 1"/>
  </asset>
  <worldbody>
    <body name="robot">
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0"/>
      <inertial pos="0 0 0" mass="2.8" diaginertia="0.025 0.025 0.025"/>
      <geom name="footprint" type="sphere" size="0.12" pos="0 0 0.1"
            contype="1" conaffinity="0" condim="1" group="3" rgba="1 0 0 0.2"/>
      <geom name="body_visual" type="box" size="0.1175 0.1 0.07" pos="0 0 0.1"
            contype="0" conaffinity="0" group="1" material="rosbot_body"/>
      <geom name="lidar_visual" type="cylinder" size="0.035 0.02" pos="0 0 0.2"
            contype="0" conaffinity="0" group="1" material="rosbot_lidar"/>
      <site name="lidar" pos="0 0 0.2"/>
      <site name="ir_fl" pos="0.11 0.05 0.03" euler="0 0 0.13"/>
      <site name="ir_fr" pos="0.11 -0.05 0.03" euler="0 0 -0.13"/>
      <site name="ir_rl" pos="-0.11 0.05 0.03" euler="0 0 3.0116"/>
      <site name="ir_rr" pos="-0.11 -0.05 0.03" euler="0 0 -3.0116"/>
    </body>
  </worldbody>
</mujoco>
