<?xml version="1.0"?>
<!--
  The simulated MCDEA (mcdea_sim_node) with its default device: the paper's
  prototype (scene paper_case_a: flat-state magnet centre distance
  device.gap = 1.35 mm, laser stand-off sensor.standoff = 30 mm).

  Frame mcdea: z up, origin midway between the two magnet centres when both
  membranes are flat. Membrane I (magnet I) is the upper one, membrane II
  the lower one. Each magnet moves along z on a prismatic joint whose
  position is its displacement d (m, upward positive: d_I, d_II of the
  readings); the joints' limits are the lasers' measurable range
  (20 .. 40 mm at 30 mm stand-off: d within +-10 mm).

  laser_I and laser_II are the frames of the sensor_msgs/Range readings
  (laser_I/range, laser_II/range): each beam is the frame's +x axis, as
  Range defines it. laser_I sits 30 mm above magnet I's flat position
  looking down (-z of mcdea), laser_II 30 mm below magnet II's looking up
  (+z), so range_I = 0.030 - d_I and range_II = 0.030 + d_II.

  Another gap or stand-off moves the frames: magnet I at z = +gap/2,
  magnet II at z = -gap/2, laser_I at z = gap/2 + standoff, laser_II at
  z = -(gap/2 + standoff). With the node's frame_prefix, give
  robot_state_publisher the same frame_prefix.
-->
<robot name="mcdea">
  <material name="magnet"><color rgba="0.55 0.55 0.6 1.0"/></material>
  <material name="laser"><color rgba="0.9 0.3 0.1 1.0"/></material>

  <link name="mcdea"/>

  <link name="magnet_I">
    <visual>
      <geometry><cylinder radius="0.0075" length="0.0005"/></geometry>
      <material name="magnet"/>
    </visual>
  </link>
  <joint name="magnet_I_displacement" type="prismatic">
    <parent link="mcdea"/>
    <child link="magnet_I"/>
    <origin xyz="0 0 0.000675" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.010" upper="0.010" effort="10.0" velocity="10.0"/>
  </joint>

  <link name="magnet_II">
    <visual>
      <geometry><cylinder radius="0.0075" length="0.0005"/></geometry>
      <material name="magnet"/>
    </visual>
  </link>
  <joint name="magnet_II_displacement" type="prismatic">
    <parent link="mcdea"/>
    <child link="magnet_II"/>
    <origin xyz="0 0 -0.000675" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.010" upper="0.010" effort="10.0" velocity="10.0"/>
  </joint>

  <!-- the beam is +x of each laser frame: pitch +pi/2 turns +x to -z (down),
       pitch -pi/2 turns it to +z (up) -->
  <link name="laser_I">
    <visual>
      <origin xyz="-0.005 0 0" rpy="0 0 0"/>
      <geometry><box size="0.010 0.008 0.008"/></geometry>
      <material name="laser"/>
    </visual>
  </link>
  <joint name="laser_I_mount" type="fixed">
    <parent link="mcdea"/>
    <child link="laser_I"/>
    <origin xyz="0 0 0.030675" rpy="0 1.5707963267948966 0"/>
  </joint>

  <link name="laser_II">
    <visual>
      <origin xyz="-0.005 0 0" rpy="0 0 0"/>
      <geometry><box size="0.010 0.008 0.008"/></geometry>
      <material name="laser"/>
    </visual>
  </link>
  <joint name="laser_II_mount" type="fixed">
    <parent link="mcdea"/>
    <child link="laser_II"/>
    <origin xyz="0 0 -0.030675" rpy="0 -1.5707963267948966 0"/>
  </joint>
</robot>
