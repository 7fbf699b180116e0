<!-- Environment A of the paper (section V-A) as a MuJoCo scene: a puck-shaped robot that slides in
     the plane, a vase and a toy as free bodies on the floor. Metres, kilograms, seconds.

     The robot: a cylinder (radius 0.35 m, 0.7 m tall, 10 kg) on two slide joints, x and y, each
     driven by a force motor; it does not touch the floor (contype 2 / conaffinity 2), so it
     slides without Coulomb friction; the plant sets the joints' viscous damping.
     The vase: 1.5 kg, 1.3 m tall, a belly of radius 0.5 m (the obstacles' radius in the configs)
     on a foot of radius 0.12 m: its centre of mass is 0.53 m up, so it falls once tilted about
     13 degrees. A robot driving into it at full thrust knocks it over; a gentle nudge rocks it.
     The toy: a low drum of radius 0.5 m, 1.6 kg, on a slippery base (friction 0.3): pushed, it
     slides and stays upright.
     The plant moves each free body whose name is an obstacle of the experiment's environment
     to that obstacle's centre, and the goal marker to the goal. -->
<mujoco model="chatmpc_navigation_env_a">
  <compiler angle="degree"/>
  <option timestep="0.005" gravity="0 0 -9.81" integrator="implicitfast"/>
  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.15 0.15 0.15" specular="0 0 0"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.62 0.62 0.6" rgb2="0.5 0.5 0.48"
             width="512" height="512"/>
    <material name="floor" texture="grid" texrepeat="12 12" reflectance="0"/>
  </asset>
  <worldbody>
    <light name="sun" pos="-2.5 -2.5 8" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
    <camera name="overview" pos="-2.5 -10 6.5" xyaxes="1 0 0 0 0.64 0.77"/>
    <camera name="top" pos="-2.5 -2.5 13" xyaxes="1 0 0 0 1 0"/>
    <geom name="floor" type="plane" size="12 12 0.1" material="floor" friction="0.3 0.005 0.0001"
          contype="1" conaffinity="1"/>
    <site name="goal" pos="0 0 0.005" type="cylinder" size="0.1 0.005" rgba="0.1 0.7 0.2 1"/>

    <body name="robot" pos="0 0 0.4">
      <joint name="robot_x" type="slide" axis="1 0 0" damping="1"/>
      <joint name="robot_y" type="slide" axis="0 1 0" damping="1"/>
      <geom name="robot" type="cylinder" size="0.35 0.35" mass="10" rgba="0.15 0.35 0.8 1"
            friction="0.4 0.005 0.0001" contype="2" conaffinity="2"/>
      <geom name="robot_front" type="box" size="0.05 0.05 0.01" pos="0.27 0 0.36" rgba="1 1 1 1"
            contype="0" conaffinity="0" mass="0"/>
    </body>

    <body name="vase" pos="-1 -3 0">
      <freejoint name="vase"/>
      <geom name="vase_foot" type="cylinder" size="0.12 0.05" pos="0 0 0.05" mass="0.3"
            friction="0.9 0.005 0.0001" rgba="0.55 0.2 0.15 1" contype="3" conaffinity="3"/>
      <geom name="vase_belly" type="ellipsoid" size="0.5 0.5 0.45" pos="0 0 0.55" mass="1.0"
            friction="0.9 0.005 0.0001" rgba="0.85 0.35 0.25 1" contype="3" conaffinity="3"/>
      <geom name="vase_neck" type="cylinder" size="0.18 0.15" pos="0 0 1.15" mass="0.2"
            friction="0.9 0.005 0.0001" rgba="0.85 0.35 0.25 1" contype="3" conaffinity="3"/>
    </body>

    <body name="toy" pos="-3 -1 0">
      <freejoint name="toy"/>
      <geom name="toy" type="cylinder" size="0.5 0.15" pos="0 0 0.15" mass="1.5"
            friction="0.3 0.005 0.0001" rgba="0.95 0.75 0.15 1" contype="3" conaffinity="3"/>
      <geom name="toy_top" type="cylinder" size="0.2 0.04" pos="0 0 0.34" mass="0.1"
            rgba="0.2 0.6 0.9 1" contype="3" conaffinity="3"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="force_x" joint="robot_x" gear="1" ctrllimited="false"/>
    <motor name="force_y" joint="robot_y" gear="1" ctrllimited="false"/>
  </actuator>
</mujoco>
