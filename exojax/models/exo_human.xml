<!-- exojax: lower-limb exoskeleton with a human coupled to it, walking between parallel bars.
     Default subject: 74.2 kg, 175.5 cm (the paper's). Every number is cited or stated as an
     assumption in models/README.md; exojax.model.build_spec rewrites the subject-dependent ones
     for another subject. Sagittal plane: x forward, z up, hinges about y. Angles in radians. -->
<mujoco model="exo_human">
  <compiler angle="radian" autolimits="true"/>
  <!-- Newton capped where it still converges (a test checks it against a tight setting); the
       line search as short as MJX's parity allows, since MJX runs all its trips every iteration. -->
  <option timestep="0.002" integrator="implicitfast" solver="Newton" iterations="8"
          ls_iterations="4" cone="pyramidal"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.82" rgb2="0.72 0.72 0.70"
             width="512" height="512"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <material name="exo" rgba="0.25 0.30 0.38 1"/>
    <material name="skin" rgba="0.87 0.72 0.60 0.85"/>
    <material name="bar" rgba="0.65 0.55 0.35 1"/>
  </asset>
  <default>
    <!-- Nothing collides unless named in <contact>: only the foot spheres meet the floor. -->
    <geom contype="0" conaffinity="0"/>
    <default class="exo"><geom material="exo"/></default>
    <default class="skin"><geom material="skin"/></default>
    <default class="contact"><geom type="sphere" size="0.02" material="exo"/></default>
    <!-- Hip flexion, knee flexion and ankle dorsiflexion are positive. -->
    <default class="hip"><joint type="hinge" axis="0 -1 0" range="-0.52 1.75" damping="2.0" armature="0.06"/></default>
    <default class="knee"><joint type="hinge" axis="0 1 0" range="-0.09 2.09" damping="1.5" armature="0.06"/></default>
    <default class="ankle"><joint type="hinge" axis="0 -1 0" range="-0.70 0.52" damping="0.5" armature="0.02"/></default>
    <!-- Torque motors with a 10 ms first-order lag: without it a P loop is stable for every
         gain and Ziegler-Nichols has no ultimate gain. -->
    <default class="motor"><general dyntype="filterexact" dynprm="0.01" gainprm="1" biastype="none"/></default>
  </default>
  <worldbody>
    <light name="key" pos="1 -3 4" dir="-0.2 0.6 -1" directional="true"/>
    <geom name="floor" type="plane" size="8 3 0.1" material="floor"/>
    <!-- Parallel bars (drawn only: the hands on them are the trunk's support below). -->
    <geom name="bar_l" type="capsule" fromto="-1 0.33 0.85 5 0.33 0.85" size="0.02" material="bar"/>
    <geom name="bar_r" type="capsule" fromto="-1 -0.33 0.85 5 -0.33 0.85" size="0.02" material="bar"/>
    <geom name="post_l0" type="cylinder" fromto="-1 0.33 0 -1 0.33 0.85" size="0.025" material="bar"/>
    <geom name="post_l1" type="cylinder" fromto="2 0.33 0 2 0.33 0.85" size="0.025" material="bar"/>
    <geom name="post_l2" type="cylinder" fromto="5 0.33 0 5 0.33 0.85" size="0.025" material="bar"/>
    <geom name="post_r0" type="cylinder" fromto="-1 -0.33 0 -1 -0.33 0.85" size="0.025" material="bar"/>
    <geom name="post_r1" type="cylinder" fromto="2 -0.33 0 2 -0.33 0.85" size="0.025" material="bar"/>
    <geom name="post_r2" type="cylinder" fromto="5 -0.33 0 5 -0.33 0.85" size="0.025" material="bar"/>
    <body name="waist" pos="0 0 0.93015">
      <!-- The hands on the bars: the trunk slides along them (passive, damped) and moves
           vertically only through a stiff spring-damper (the arms). It does not pitch. -->
      <joint name="trunk_x" type="slide" axis="1 0 0" damping="30"/>
      <joint name="trunk_z" type="slide" axis="0 0 1" stiffness="10000"
             springref="0.089271" damping="2000"/>
      <inertial mass="7" pos="0 0 0" diaginertia="0.3 0.1 0.3"/>
      <geom name="exo_waist" class="exo" type="capsule" fromto="-0.06 -0.17 0 -0.06 0.17 0" size="0.03"/>
      <camera name="side" mode="trackcom" pos="0.4 -3.2 0.1" xyaxes="1 0 0 0 0.1 1"/>
      <body name="hat">
        <!-- Head, arms and trunk (Winter). Its centre of mass does not enter the dynamics: the
             trunk only translates. -->
        <inertial mass="50.3076" pos="0 0 0.3" diaginertia="3 3 1"/>
        <geom name="torso" class="skin" type="capsule" fromto="0 0 0.08 0 0 0.45" size="0.14"/>
        <geom name="head" class="skin" type="sphere" pos="0 0 0.68" size="0.1"/>
        <geom name="arm_l" class="skin" type="capsule" fromto="0 0.2 0.45 0.15 0.33 -0.05" size="0.04"/>
        <geom name="arm_r" class="skin" type="capsule" fromto="0 -0.2 0.45 0.15 -0.33 -0.05" size="0.04"/>
      </body>
    <body name="exo_femur_l" pos="0 0.09 0">
      <joint name="hip_l" class="hip"/>
      <inertial mass="2.5" pos="0 0 -0.326781" diaginertia="0.0473289 0.0473289 0.000473289"/>
      <geom name="exo_femur_l" class="exo" type="capsule" fromto="0 0 0 0 0 -0.429975" pos="0 0 0" size="0.018"/>
      <body name="thigh_l">
        <inertial mass="7.42" pos="0 0 -0.186179" diaginertia="0.143118 0.143118 0.0143118"/>
        <geom name="thigh_l" class="skin" type="capsule" fromto="0 0 0 0 0 -0.429975" size="0.065"/>
      </body>
      <body name="exo_tibia_l" pos="0 0 -0.429975">
        <joint name="knee_l" class="knee"/>
        <inertial mass="1.8" pos="0 0 -0.311805" diaginertia="0.0362427 0.0362427 0.000362427"/>
        <geom name="exo_tibia_l" class="exo" type="capsule" fromto="0 0 0 0 0 -0.43173" size="0.016"/>
        <body name="shank_l">
          <inertial mass="3.4503" pos="0 0 -0.186939" diaginertia="0.0586537 0.0586537 0.00586537"/>
          <geom name="shank_l" class="skin" type="capsule" fromto="0 0 0 0 0 -0.43173" size="0.045"/>
        </body>
        <body name="exo_foot_l" pos="0 0 -0.43173">
          <joint name="ankle_l" class="ankle"/>
          <inertial mass="0.6" pos="0.06669 0 -0.068445" diaginertia="3.55804e-05 0.00355804 0.00355804"/>
          <site name="ankle_l" pos="0 0 0"/>
          <geom name="heel_l" class="contact" pos="-0.04669 0 -0.048445"/>
          <geom name="toe_l" class="contact" pos="0.18007 0 -0.048445"/>
          <body name="foot_l">
            <inertial mass="1.0759" pos="0.06669 0 -0.0342225" diaginertia="0.00172743 0.0172743 0.0172743"/>
            <geom name="foot_l" class="skin" type="capsule" fromto="-0.04669 0 -0.048445 0.18007 0 -0.048445" size="0.035"/>
          </body>
        </body>
      </body>
    </body>
    <body name="exo_femur_r" pos="0 -0.09 0">
      <joint name="hip_r" class="hip"/>
      <inertial mass="2.5" pos="0 0 -0.326781" diaginertia="0.0473289 0.0473289 0.000473289"/>
      <geom name="exo_femur_r" class="exo" type="capsule" fromto="0 0 0 0 0 -0.429975" pos="0 0 0" size="0.018"/>
      <body name="thigh_r">
        <inertial mass="7.42" pos="0 0 -0.186179" diaginertia="0.143118 0.143118 0.0143118"/>
        <geom name="thigh_r" class="skin" type="capsule" fromto="0 0 0 0 0 -0.429975" size="0.065"/>
      </body>
      <body name="exo_tibia_r" pos="0 0 -0.429975">
        <joint name="knee_r" class="knee"/>
        <inertial mass="1.8" pos="0 0 -0.311805" diaginertia="0.0362427 0.0362427 0.000362427"/>
        <geom name="exo_tibia_r" class="exo" type="capsule" fromto="0 0 0 0 0 -0.43173" size="0.016"/>
        <body name="shank_r">
          <inertial mass="3.4503" pos="0 0 -0.186939" diaginertia="0.0586537 0.0586537 0.00586537"/>
          <geom name="shank_r" class="skin" type="capsule" fromto="0 0 0 0 0 -0.43173" size="0.045"/>
        </body>
        <body name="exo_foot_r" pos="0 0 -0.43173">
          <joint name="ankle_r" class="ankle"/>
          <inertial mass="0.6" pos="0.06669 0 -0.068445" diaginertia="3.55804e-05 0.00355804 0.00355804"/>
          <site name="ankle_r" pos="0 0 0"/>
          <geom name="heel_r" class="contact" pos="-0.04669 0 -0.048445"/>
          <geom name="toe_r" class="contact" pos="0.18007 0 -0.048445"/>
          <body name="foot_r">
            <inertial mass="1.0759" pos="0.06669 0 -0.0342225" diaginertia="0.00172743 0.0172743 0.0172743"/>
            <geom name="foot_r" class="skin" type="capsule" fromto="-0.04669 0 -0.048445 0.18007 0 -0.048445" size="0.035"/>
          </body>
        </body>
      </body>
    </body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="floor" geom2="heel_l" condim="3" friction="0.5 0.5"/>
    <pair geom1="floor" geom2="toe_l" condim="3" friction="0.5 0.5"/>
    <pair geom1="floor" geom2="heel_r" condim="3" friction="0.5 0.5"/>
    <pair geom1="floor" geom2="toe_r" condim="3" friction="0.5 0.5"/>
  </contact>
  <actuator>
    <general name="hip_l" class="motor" joint="hip_l" ctrlrange="-100 100"/>
    <general name="knee_l" class="motor" joint="knee_l" ctrlrange="-100 100"/>
    <general name="ankle_l" class="motor" joint="ankle_l" ctrlrange="-60 60"/>
    <general name="hip_r" class="motor" joint="hip_r" ctrlrange="-100 100"/>
    <general name="knee_r" class="motor" joint="knee_r" ctrlrange="-100 100"/>
    <general name="ankle_r" class="motor" joint="ankle_r" ctrlrange="-60 60"/>
  </actuator>
</mujoco>
