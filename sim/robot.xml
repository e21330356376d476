<!--
  A four-wheeled skid-steer delivery robot (about 60 kg with a nominal payload).
  Wheels: spheres of radius 0.15 m on hinge joints about the body y axis, driven by
  DC hub motors. Each motor is a `general` actuator whose control is the terminal
  voltage and whose force is the DC-motor law tau = K/R * V - K^2/R * omega (gain and
  bias are rewritten at run time from the motor model: resistance, torque constant,
  temperature). The ground is added by sim/robot.py with dm_control.mjcf: each wheel
  collides only with its own contact plane (contype bit 1..4), a mocap plane kept
  tangent to the terrain under that wheel; the heightfield itself is for display.
  Frames: world x east, y north, z up; body x forward, y left, z up.
-->
<mujoco model="delivery_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" gravity="0 0 -9.81">
    <flag energy="disable"/>
  </option>
  <size memory="4M"/>

  <default>
    <default class="wheel">
      <geom type="sphere" size="0.15" mass="2.5" contype="1" conaffinity="0" condim="3"
            friction="0.95 0.005 0.0001" priority="1" rgba="0.15 0.15 0.15 1"/>
      <joint type="hinge" axis="0 1 0" damping="0.05" frictionloss="0.25" armature="0.02"/>
    </default>
    <default class="suspension">
      <!-- Trailing-arm suspension as a vertical slide: 15 kN/m, about 1 cm static
           deflection, damping ratio about 0.5 with a quarter of the robot's mass. -->
      <joint type="slide" axis="0 0 1" stiffness="15000" springref="0.01" damping="450"
             range="-0.04 0.04" armature="0.1"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0.2">
      <freejoint name="root"/>
      <!-- Chassis with battery and electronics: 38 kg, low centre of mass. -->
      <geom name="chassis_box" type="box" size="0.4 0.25 0.15" pos="0 0 0.1" mass="38"
            contype="0" conaffinity="0" rgba="0.85 0.85 0.8 1"/>
      <site name="imu" pos="0.05 0 0.12" size="0.02"/>
      <site name="gnss_antenna" pos="-0.2 0 0.45" size="0.02"/>
      <body name="payload" pos="0 0 0.3">
        <!-- Mass and centre of mass are rewritten at run time (no recompile). -->
        <inertial pos="0 0 0" mass="10" diaginertia="0.3 0.4 0.5"/>
        <geom name="payload_box" class="visual" type="box" size="0.3 0.2 0.05"
              rgba="0.8 0.5 0.2 1"/>
      </body>
      <body name="wheel_fl" pos="0.25 0.33 0">
        <joint name="wheel_fl_susp" class="suspension"/>
        <joint name="wheel_fl_joint" class="wheel"/>
        <geom name="wheel_fl_geom" class="wheel" contype="2"/>
      </body>
      <body name="wheel_fr" pos="0.25 -0.33 0">
        <joint name="wheel_fr_susp" class="suspension"/>
        <joint name="wheel_fr_joint" class="wheel"/>
        <geom name="wheel_fr_geom" class="wheel" contype="4"/>
      </body>
      <body name="wheel_rl" pos="-0.25 0.33 0">
        <joint name="wheel_rl_susp" class="suspension"/>
        <joint name="wheel_rl_joint" class="wheel"/>
        <geom name="wheel_rl_geom" class="wheel" contype="8"/>
      </body>
      <body name="wheel_rr" pos="-0.25 -0.33 0">
        <joint name="wheel_rr_susp" class="suspension"/>
        <joint name="wheel_rr_joint" class="wheel"/>
        <geom name="wheel_rr_geom" class="wheel" contype="16"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- ctrl = motor terminal voltage (V); gainprm = K/R, biasprm[2] = -K^2/R. -->
    <general name="motor_fl" joint="wheel_fl_joint" ctrlrange="-40 40" gainprm="3.43"
             biasprm="0 0 -4.11" biastype="affine"/>
    <general name="motor_fr" joint="wheel_fr_joint" ctrlrange="-40 40" gainprm="3.43"
             biasprm="0 0 -4.11" biastype="affine"/>
    <general name="motor_rl" joint="wheel_rl_joint" ctrlrange="-40 40" gainprm="3.43"
             biasprm="0 0 -4.11" biastype="affine"/>
    <general name="motor_rr" joint="wheel_rr_joint" ctrlrange="-40 40" gainprm="3.43"
             biasprm="0 0 -4.11" biastype="affine"/>
  </actuator>

  <sensor>
    <accelerometer name="imu_accel" site="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <framepos name="gnss_pos" objtype="site" objname="gnss_antenna"/>
    <framelinvel name="gnss_vel" objtype="site" objname="gnss_antenna"/>
    <jointvel name="wheel_fl_vel" joint="wheel_fl_joint"/>
    <jointvel name="wheel_fr_vel" joint="wheel_fr_joint"/>
    <jointvel name="wheel_rl_vel" joint="wheel_rl_joint"/>
    <jointvel name="wheel_rr_vel" joint="wheel_rr_joint"/>
  </sensor>
</mujoco>
