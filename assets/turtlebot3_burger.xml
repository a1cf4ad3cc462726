<!-- TurtleBot3 Burger, kinematic drive: a planar base (x, y, yaw) driven by a
     commanded twist. Dimensions from ROBOTIS' turtlebot3_description:
     footprint radius 0.105 m, height 0.192 m, LDS-01 at x = -0.032, z = 0.172.
     The collision proxy "footprint" is a sphere whose equator is the footprint
     disc; obstacle proxies are tall prisms, so contact is the 2D footprint
     test at every height the body covers. -->
<mujoco model="turtlebot3_burger">
  <compiler angle="radian"/>
  <asset>
    <material name="tb3_body" rgba="0.25 0.25 0.25 1"/>
    <material name="tb3_lidar" rgba="0.1 0.1 0.1 1"/>
  </asset>
  <worldbody>
    <body name="robot">
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.0087 0.0087 0.0087"/>
      <geom name="footprint" type="sphere" size="0.105" pos="0 0 0.1"
            contype="1" conaffinity="0" condim="1" group="3" rgba="1 0 0 0.2"/>
      <geom name="body_visual" type="cylinder" size="0.105 0.075" pos="0 0 0.085"
            contype="0" conaffinity="0" group="1" material="tb3_body"/>
      <geom name="lidar_visual" type="cylinder" size="0.035 0.02" pos="-0.032 0 0.172"
            contype="0" conaffinity="0" group="1" material="tb3_lidar"/>
      <site name="lidar" pos="-0.032 0 0.172"/>
    </body>
  </worldbody>
</mujoco>
