<mujoco model="busuq_city_bus_7dof">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <size nuserdata="4"/>
  <visual><global offwidth="960" offheight="540"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512" rgb1="0.32 0.34 0.36" rgb2="0.27 0.29 0.31"/>
    <material name="road" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <material name="paint" rgba="0.85 0.45 0.12 0.55"/>
    <material name="rubber" rgba="0.08 0.08 0.08 1"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 -6 12" dir="0 0.4 -1" directional="true"/>
    <geom name="ground" type="plane" size="40 10 0.1" material="road" contype="0" conaffinity="0"/>
    <camera name="side_view" pos="2 -16 3.5" xyaxes="1 0 0 0 0.25 1" mode="fixed"/>
    <body name="sprung_body" pos="0 0 1.1">
      <joint name="heave" type="slide" axis="0 0 1"/>
      <joint name="roll" type="hinge" axis="1 0 0"/>
      <joint name="pitch" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 0" mass="12200.0" diaginertia="9882.0 109800.0 109800.0"/>
      <geom name="body_shell" type="box" material="paint" contype="0" conaffinity="0" mass="0" pos="0 0 1.0499999999999998" size="6.0 1.275 1.45"/>
      <site name="mount_fl" pos="4.425 0.872 -0.27200000000000013" size="0.06"/>
      <site name="mount_fr" pos="4.425 -0.872 -0.27200000000000013" size="0.06"/>
      <site name="mount_rl" pos="-4.425 0.7645 -0.27200000000000013" size="0.06"/>
      <site name="mount_rr" pos="-4.425 -0.7645 -0.27200000000000013" size="0.06"/>
    </body>
    <body name="wheel_fl" pos="4.425 0.872 0.478">
      <joint name="wheel_fl_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="435.0" diaginertia="40 60 40"/>
      <geom name="wheel_fl_tyre" type="cylinder" material="rubber" contype="0" conaffinity="0" mass="0" size="0.478 0.15" euler="1.5707963267948966 0 0"/>
      <site name="hub_fl" pos="0 0 0" size="0.05"/>
    </body>
    <body name="wheel_fr" pos="4.425 -0.872 0.478">
      <joint name="wheel_fr_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="435.0" diaginertia="40 60 40"/>
      <geom name="wheel_fr_tyre" type="cylinder" material="rubber" contype="0" conaffinity="0" mass="0" size="0.478 0.15" euler="1.5707963267948966 0 0"/>
      <site name="hub_fr" pos="0 0 0" size="0.05"/>
    </body>
    <body name="wheel_rl" pos="-4.425 0.7645 0.478">
      <joint name="wheel_rl_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="435.0" diaginertia="40 60 40"/>
      <geom name="wheel_rl_tyre" type="cylinder" material="rubber" contype="0" conaffinity="0" mass="0" size="0.478 0.15" euler="1.5707963267948966 0 0"/>
      <site name="hub_rl" pos="0 0 0" size="0.05"/>
    </body>
    <body name="wheel_rr" pos="-4.425 -0.7645 0.478">
      <joint name="wheel_rr_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="435.0" diaginertia="40 60 40"/>
      <geom name="wheel_rr_tyre" type="cylinder" material="rubber" contype="0" conaffinity="0" mass="0" size="0.478 0.15" euler="1.5707963267948966 0 0"/>
      <site name="hub_rr" pos="0 0 0" size="0.05"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="deflection_fl">
      <joint joint="heave" coef="1"/>
      <joint joint="roll" coef="0.872"/>
      <joint joint="pitch" coef="4.425"/>
      <joint joint="wheel_fl_z" coef="-1"/>
    </fixed>
    <fixed name="deflection_fr">
      <joint joint="heave" coef="1"/>
      <joint joint="roll" coef="-0.872"/>
      <joint joint="pitch" coef="4.425"/>
      <joint joint="wheel_fr_z" coef="-1"/>
    </fixed>
    <fixed name="deflection_rl">
      <joint joint="heave" coef="1"/>
      <joint joint="roll" coef="0.7645"/>
      <joint joint="pitch" coef="-4.425"/>
      <joint joint="wheel_rl_z" coef="-1"/>
    </fixed>
    <fixed name="deflection_rr">
      <joint joint="heave" coef="1"/>
      <joint joint="roll" coef="-0.7645"/>
      <joint joint="pitch" coef="-4.425"/>
      <joint joint="wheel_rr_z" coef="-1"/>
    </fixed>
  </tendon>
  <actuator>
    <general name="air_spring_fl" tendon="deflection_fl" gaintype="affine" gainprm="0 0 -1" biastype="user" biasprm="7301.0 0.042 813392.857142857 0.28904698630624115 1.3 101000.0 0.0 0.0 0.0 0.0"/>
    <general name="air_spring_fr" tendon="deflection_fr" gaintype="affine" gainprm="0 0 -1" biastype="user" biasprm="7301.0 0.042 813392.857142857 0.28904698630624115 1.3 101000.0 1.0 0.0 0.0 0.0"/>
    <general name="air_spring_rl" tendon="deflection_rl" gaintype="affine" gainprm="0 0 -1" biastype="user" biasprm="7301.0 0.042 813392.857142857 0.28904698630624115 1.3 101000.0 2.0 0.0 0.0 0.0"/>
    <general name="air_spring_rr" tendon="deflection_rr" gaintype="affine" gainprm="0 0 -1" biastype="user" biasprm="7301.0 0.042 813392.857142857 0.28904698630624115 1.3 101000.0 3.0 0.0 0.0 0.0"/>
    <motor name="active_fl" tendon="deflection_fl" gear="1"/>
    <motor name="active_fr" tendon="deflection_fr" gear="1"/>
    <motor name="active_rl" tendon="deflection_rl" gear="1"/>
    <motor name="active_rr" tendon="deflection_rr" gear="1"/>
    <general name="tyre_fl" joint="wheel_fl_z" dyntype="integrator" gaintype="fixed" gainprm="650000.0" biastype="affine" biasprm="34187.85 -650000.0 0"/>
    <general name="tyre_fr" joint="wheel_fr_z" dyntype="integrator" gaintype="fixed" gainprm="650000.0" biastype="affine" biasprm="34187.85 -650000.0 0"/>
    <general name="tyre_rl" joint="wheel_rl_z" dyntype="integrator" gaintype="fixed" gainprm="650000.0" biastype="affine" biasprm="34187.85 -650000.0 0"/>
    <general name="tyre_rr" joint="wheel_rr_z" dyntype="integrator" gaintype="fixed" gainprm="650000.0" biastype="affine" biasprm="34187.85 -650000.0 0"/>
  </actuator>
</mujoco>
