<!-- A user's exoskeleton for tests/test_user_model.py, unlike the built-in one in names and
     build: a fixed-base pair of legs hanging from a support frame (no trunk joints), its own
     joint and actuator names (the left actuators mapped by name, the right ones found as their
     joints' only actuators, the right knee's unnamed), other masses, the right side limited by
     forcerange instead of ctrlrange, and capsule feet that hang 0.25 m above the floor. Sign
     convention as exojax's: hip and knee flexion and ankle dorsiflexion positive, zero is a
     straight leg with a flat foot. -->
<mujoco model="hanging_legs">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" solver="Newton" iterations="8"
          ls_iterations="4" cone="pyramidal"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <default class="hipj"><joint type="hinge" axis="0 -1 0" range="-0.6 1.8" damping="2.5" armature="0.05"/></default>
    <default class="kneej"><joint type="hinge" axis="0 1 0" range="-0.1 2.1" damping="1.2" armature="0.05"/></default>
    <default class="anklej"><joint type="hinge" axis="0 -1 0" range="-0.8 0.6" damping="0.4" armature="0.02"/></default>
    <default class="drive"><general dyntype="filterexact" dynprm="0.012" gainprm="1" biastype="none"/></default>
    <default class="sole"><geom type="capsule" size="0.025"/></default>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="5 5 0.1"/>
    <geom name="frame" type="box" pos="0 0 1.25" size="0.05 0.3 0.02"/>
    <body name="pelvis" pos="0 0 1.15">
      <inertial mass="8" pos="0 0 0" diaginertia="0.2 0.1 0.2"/>
      <body name="LThigh" pos="0 0.1 0">
        <joint name="LHipFlex" class="hipj"/>
        <inertial mass="6.5" pos="0 0 -0.17" diaginertia="0.12 0.12 0.012"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.05"/>
        <body name="LShank" pos="0 0 -0.4">
          <joint name="LKneeFlex" class="kneej"/>
          <inertial mass="3.2" pos="0 0 -0.18" diaginertia="0.05 0.05 0.005"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.42" size="0.04"/>
          <body name="LFoot" pos="0 0 -0.42">
            <joint name="LAnkleDF" class="anklej"/>
            <inertial mass="1.1" pos="0.05 0 -0.04" diaginertia="0.001 0.006 0.006"/>
            <geom name="LSole" class="sole" fromto="-0.05 0 -0.06 0.18 0 -0.06"/>
          </body>
        </body>
      </body>
      <body name="RThigh" pos="0 -0.1 0">
        <joint name="RHipFlex" class="hipj"/>
        <inertial mass="6.5" pos="0 0 -0.17" diaginertia="0.12 0.12 0.012"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.4" size="0.05"/>
        <body name="RShank" pos="0 0 -0.4">
          <joint name="RKneeFlex" class="kneej"/>
          <inertial mass="3.2" pos="0 0 -0.18" diaginertia="0.05 0.05 0.005"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.42" size="0.04"/>
          <body name="RFoot" pos="0 0 -0.42">
            <joint name="RAnkleDF" class="anklej"/>
            <inertial mass="1.1" pos="0.05 0 -0.04" diaginertia="0.001 0.006 0.006"/>
            <geom name="RSole" class="sole" fromto="-0.05 0 -0.06 0.18 0 -0.06"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="ground" geom2="LSole"/>
    <pair geom1="ground" geom2="RSole"/>
  </contact>
  <actuator>
    <general name="act_hip_left" class="drive" joint="LHipFlex" ctrlrange="-120 120"/>
    <general name="act_knee_left" class="drive" joint="LKneeFlex" ctrlrange="-90 90"/>
    <general name="act_ankle_left" class="drive" joint="LAnkleDF" ctrlrange="-50 50"/>
    <general name="motor_r1" class="drive" joint="RHipFlex" forcerange="-120 120"/>
    <general class="drive" joint="RKneeFlex" forcerange="-90 90"/>
    <general name="motor_r3" class="drive" joint="RAnkleDF" forcerange="-50 50"/>
  </actuator>
</mujoco>
