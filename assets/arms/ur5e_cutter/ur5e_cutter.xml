<mujoco model="ur5e_cutter">
  <!--
    A 6-DoF arm with UR5e kinematics (public DH parameters) and a compact opposed-blade cutter.
    Built directly from the DH table: body k+1 sits in body k at pos (a_k, 0, d_k), quat Rx(alpha_k), and every
    joint turns about its body's local z axis, so joint angles equal the UR's DH angles.
      d  = (0.1625, 0, 0, 0.1333, 0.0997, 0.0996) m
      a  = (0, -0.425, -0.3922, 0, 0, 0) m
      alpha = (pi/2, 0, 0, pi/2, -pi/2, 0)
    Link geometry is primitive (cylinders / capsules); link masses follow the UR5e datasheet values.
    Tool axis: +z of the `flange` body / `tcp` site is the approach direction (away from the wrist); the two
    blades close along the tcp's x axis; the cutting point (`tcp` site) lies between the blade tips.
    Every body has gravcomp="1": like the UR's own controller, gravity is compensated, so the position servos
    only see tracking error (no sag under the 8 kg upper arm).
    Collision bits: arm contype 2, conaffinity 5 (= floor/pot bit 1 + plant bit 4), so the arm touches the
    floor, pot and plant colliders but never itself.
  -->
  <compiler angle="radian" autolimits="true"/>

  <option integrator="implicitfast"/>

  <default>
    <default class="ur5e">
      <!-- armature 0.1 kg m^2: reflected rotor inertia of a ~100:1 harmonic drive; damping 1 N m s/rad:
           friction-like loss that keeps free joints from ringing. -->
      <joint axis="0 0 1" armature="0.1" damping="1"/>
      <default class="size3">
        <!-- Base, shoulder and elbow joints: 150 N m peak torque (UR5e size-3 joints). kp 3000 N m/rad,
             kv 80 N m s/rad: a small step is 90 % done after one 50 ms control step at 20 Hz and settles
             with <= 6 % overshoot (measured; tests/test_scene.py checks it). -->
        <joint actuatorfrcrange="-150 150"/>
        <position kp="3000" kv="80" forcerange="-150 150"/>
        <default class="size3_limited">
          <!-- Elbow limited to +-pi: the forearm folds onto the upper arm beyond it. -->
          <joint range="-3.14159 3.14159"/>
          <position ctrlrange="-3.14159 3.14159"/>
        </default>
      </default>
      <default class="size1">
        <!-- Wrist joints: 28 N m peak torque (UR5e size-1 joints); kp 500 N m/rad, kv 12 N m s/rad (near
             critical damping with the 0.1 kg m^2 armature: 2 sqrt(500 * 0.1) = 14). -->
        <joint actuatorfrcrange="-28 28"/>
        <position kp="500" kv="12" forcerange="-28 28"/>
      </default>
      <default class="visual">
        <geom type="capsule" contype="0" conaffinity="0" group="2" density="0" rgba="0.55 0.6 0.65 1"/>
        <default class="visual_dark">
          <geom rgba="0.12 0.12 0.14 1"/>
        </default>
      </default>
      <default class="collision">
        <geom type="capsule" contype="2" conaffinity="5" group="3" density="0" condim="3"
              rgba="0.8 0.2 0.2 0.3"/>
      </default>
      <site size="0.004" group="4" rgba="1 0 0 1"/>
    </default>
  </default>

  <worldbody>
    <!-- The arm base: frame 0 of the DH chain, z up, mounted by the scene on its pedestal. -->
    <body name="base" childclass="ur5e">
      <!-- Base flange: 0.075 m radius, 0.09 m tall housing of the base joint motor. -->
      <geom class="visual_dark" type="cylinder" size="0.075 0.045" pos="0 0 0.045"/>
      <inertial pos="0 0 0.04" mass="4.0" diaginertia="0.0061 0.0061 0.01"/>

      <body name="shoulder_link" gravcomp="1">
        <joint name="shoulder_pan" class="size3" range="-3.14159 3.14159"/>
        <!-- UR5e shoulder: 3.761 kg. -->
        <inertial pos="0 0 0.12" mass="3.761" diaginertia="0.0102675 0.0102675 0.00666"/>
        <geom class="visual" type="cylinder" size="0.06 0.05" pos="0 0 0.12"/>
        <!-- Shoulder-lift motor housing along the joint-2 axis (-y here), 0.138 m UR shoulder offset. -->
        <geom class="visual" type="cylinder" fromto="0 0.01 0.1625 0 -0.138 0.1625" size="0.06"/>
        <geom class="collision" fromto="0 0 0.08 0 0 0.2" size="0.06"/>

        <body name="upper_arm_link" gravcomp="1" pos="0 0 0.1625" quat="0.70710678 0.70710678 0 0">
          <joint name="shoulder_lift" class="size3" range="-3.14159 3.14159"/>
          <!-- UR5e upper arm: 8.058 kg, COM half-way along a2 = -0.425 m, offset 0.138 m along the joint. -->
          <inertial pos="-0.2125 0 0.138" mass="8.058" diaginertia="0.0151 0.1337 0.1337"/>
          <geom class="visual" fromto="-0.06 0 0.138 -0.365 0 0.138" size="0.054"/>
          <geom class="visual_dark" type="cylinder" fromto="-0.425 0 0.19 -0.425 0 0.0" size="0.055"/>
          <geom class="collision" fromto="-0.04 0 0.138 -0.425 0 0.138" size="0.06"/>

          <body name="forearm_link" gravcomp="1" pos="-0.425 0 0">
            <joint name="elbow" class="size3_limited"/>
            <!-- UR5e forearm: 2.846 kg, COM half-way along a3 = -0.3922 m, offset 0.007 m (0.138 - 0.131). -->
            <inertial pos="-0.1961 0 0.007" mass="2.846" diaginertia="0.0025 0.0365 0.0365"/>
            <geom class="visual" fromto="-0.06 0 0.007 -0.35 0 0.007" size="0.04"/>
            <geom class="collision" fromto="-0.06 0 0.007 -0.3922 0 0.007" size="0.045"/>

            <body name="wrist_1_link" gravcomp="1" pos="-0.3922 0 0">
              <joint name="wrist_1" class="size1" range="-6.28319 6.28319"/>
              <!-- UR5e wrist 1: 1.37 kg. d4 = 0.1333 m runs along this joint's axis. -->
              <inertial pos="0 0 0.08" mass="1.37" diaginertia="0.0026 0.0026 0.0022"/>
              <geom class="visual_dark" type="cylinder" fromto="0 0 -0.02 0 0 0.1333" size="0.042"/>
              <geom class="collision" fromto="0 0 0.0 0 0 0.1333" size="0.045"/>

              <body name="wrist_2_link" gravcomp="1" pos="0 0 0.1333" quat="0.70710678 0.70710678 0 0">
                <joint name="wrist_2" class="size1" range="-6.28319 6.28319"/>
                <!-- UR5e wrist 2: 1.3 kg. d5 = 0.0997 m runs along this joint's axis. -->
                <inertial pos="0 0 0.05" mass="1.3" diaginertia="0.0025 0.0025 0.0021"/>
                <geom class="visual" type="cylinder" fromto="0 0 -0.04 0 0 0.0997" size="0.04"/>
                <geom class="collision" fromto="0 0 -0.02 0 0 0.0997" size="0.042"/>

                <body name="wrist_3_link" gravcomp="1" pos="0 0 0.0997" quat="0.70710678 -0.70710678 0 0">
                  <joint name="wrist_3" class="size1" range="-6.28319 6.28319"/>
                  <!-- UR5e wrist 3: 0.365 kg. d6 = 0.0996 m to the tool flange along the tool axis. -->
                  <inertial pos="0 0 0.07" mass="0.365" diaginertia="0.0003 0.0003 0.0003"/>
                  <geom class="visual_dark" type="cylinder" fromto="0 0 -0.04 0 0 0.0996" size="0.038"/>
                  <geom class="collision" fromto="0 0 -0.02 0 0 0.09" size="0.04"/>

                  <!-- Tool flange (UR `tool0`): +z is the tool axis. -->
                  <body name="flange" gravcomp="1" pos="0 0 0.0996">
                    <!-- Cutter: 0.25 kg, a 0.03 m radius 0.05 m long housing and two 0.07 m blades. -->
                    <inertial pos="0 0 0.04" mass="0.25" diaginertia="0.0002 0.0002 0.0001"/>
                    <geom name="cutter_housing" class="visual_dark" type="cylinder" size="0.03 0.025"
                          pos="0 0 0.025"/>
                    <!-- Blades: 4 mm thick, 10 mm wide (across the tool axis, along the head axis when cutting:
                         narrow so that they pass under a tilted tuft), from z 0.05 to 0.12 m, 12 mm either side of the axis
                         (an open jaw of 24 mm, about the fruit-ball diameter, so the neck fits between). -->
                    <geom name="blade_left" class="visual" type="box" size="0.002 0.005 0.035"
                          pos="-0.012 0 0.085" rgba="0.85 0.85 0.9 1"/>
                    <geom name="blade_right" class="visual" type="box" size="0.002 0.005 0.035"
                          pos="0.012 0 0.085" rgba="0.85 0.85 0.9 1"/>
                    <geom name="cutter_collision" class="collision" type="cylinder" size="0.032 0.03"
                          pos="0 0 0.03"/>
                    <geom name="blade_left_collision" class="collision" type="box" size="0.002 0.005 0.035"
                          pos="-0.012 0 0.085"/>
                    <geom name="blade_right_collision" class="collision" type="box" size="0.002 0.005 0.035"
                          pos="0.012 0 0.085"/>
                    <!-- Cutting point: between the blades, 10 mm below their tips (z 0.12 m). -->
                    <site name="tcp" pos="0 0 0.11"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <keyframe>
    <!-- home: arm raised with the elbow up, wrist level (wrist_1 = -(lift + elbow)), tool axis horizontal along
         the base's -x (the arm's front, where the scene puts the plant), blades closing horizontally.
         TCP at (-0.35, -0.1333, 0.33) m in the base frame; the lateral -0.1333 m is d4. -->
    <key name="home" qpos="0 -2.2 2.4 -0.2 1.5708 0" ctrl="0 -2.2 2.4 -0.2 1.5708 0"/>
  </keyframe>

  <actuator>
    <position class="size3" name="shoulder_pan" joint="shoulder_pan" ctrlrange="-3.14159 3.14159"/>
    <position class="size3" name="shoulder_lift" joint="shoulder_lift" ctrlrange="-3.14159 3.14159"/>
    <position class="size3_limited" name="elbow" joint="elbow"/>
    <position class="size1" name="wrist_1" joint="wrist_1" ctrlrange="-6.28319 6.28319"/>
    <position class="size1" name="wrist_2" joint="wrist_2" ctrlrange="-6.28319 6.28319"/>
    <position class="size1" name="wrist_3" joint="wrist_3" ctrlrange="-6.28319 6.28319"/>
  </actuator>
</mujoco>
