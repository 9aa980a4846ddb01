<!--
  Exactly actuated closed chain of Lee et al. 2005, section VI-B and Fig. 2.
  The paper prints no parameters; every number here is a choice of this
  project (table in models/README.md).

  Topology (5 hinges in the tree, 1 loop, 3 DOF, 3 motors):
    world
     └ base      joint1  yaw about the vertical z axis            (actuated)
        └ upper_arm (L2)  joint2  shoulder pitch                   (actuated)
           ├ crank (L4)   joint3  coaxial with joint2, turns only
           │  │                    the crank relative to L2         (actuated)
           │  └ coupler   coupler  crank-coupler hinge              (passive)
           └ forearm (L3) elbow    elbow hinge                      (passive)
    <connect> coupler tip == forearm point behind the elbow: this equality
    IS the coupler-forearm joint (a hinge there as well would leave 4 DOF
    under 3 actuators).  The coupler is parallel to L2 and as long as L2,
    the crank is as long as the forearm's rear extension, so shoulder, elbow,
    forearm-rear point and crank tip form a parallelogram.

  Sign conventions.  joint1 turns about +z (counterclockwise seen from above).
  The pitch hinges (joint2, joint3, elbow, coupler) all turn about the local
  axis 0 -1 0: a positive angle swings a link's +x end up towards +z.
    * joint2 = angle of L2 above the horizontal (in the yawed frame).
    * joint3 = angle of the crank relative to L2, measured so that at
      joint3 = 0 the crank points straight back along -x of L2.  The
      parallelogram makes the forearm parallel to the reversed crank, so
      elbow = joint3 exactly and the forearm's absolute pitch is
      joint2 + joint3; coupler = -joint3 keeps the coupler parallel to L2.
  The parallelogram flattens (singular) at joint3 = 0 or 180 deg, where it can
  switch to the crossed assembly mode; the straight-line motion (joint3 from 120
  to 70 deg) stays far from both.

  Ranges of the actuated joints (they become control-point bounds, eq. 7):
  joint3 in [15, 165] deg keeps the parallelogram 15 deg or more from its flat
  configurations (sigma_min(J_w) >= 0.039); without it the unconstrained
  minimum-torque motion folds the crank to joint3 = 178.6 deg (measured), at the
  singularity.  joint2 in [-60, 60] deg keeps the elbow above the floor
  (0.5 - 0.5 sin 60 = 0.067 m); joint1 in [-170, 170] deg is a typical base
  yaw stop.

  Reference pose.  Every joint's `ref` is its value in the start pose of the
  problem, and each body is drawn turned by that same angle about the joint
  axis, so q = 0 still means "all links along +x, crank along -x" while the
  compiled qpos0 IS the start pose (-30, -30, 120 deg; elbow 120, coupler
  -120).  The loop therefore closes at qpos0 by construction, which is where
  MuJoCo computes the connect's anchor on the forearm: (-0.15, 0, 0).  The
  keyframe "start" repeats qpos0 (radians) and fixes the assembly mode
  (parallelogram, not the crossed anti-parallelogram).

  Geometry and inertia (SI).  Shoulder 0.5 m above the floor on the base
  column (the forearm's rear point stays 0.1 m or more above the floor); L2 = 0.5 m; forearm 0.5 m ahead of the elbow plus the 0.15 m rear
  extension; crank 0.15 m; coupler 0.5 m; reach shoulder-to-tip 1.0 m.
  Every link is a uniform solid cylinder (radius 0.025 m; base column
  0.05 m): about its centre, I_axial = m r^2/2, I_transverse = m (3 r^2 + l^2)/12.
  Geoms are for display only: massless and never colliding.
-->
<mujoco model="closed_chain">
  <compiler angle="degree"/>
  <option gravity="0 0 -9.81" timestep="0.002" integrator="RK4">
    <flag contact="disable"/>
  </option>
  <default>
    <geom type="capsule" size="0.025" mass="0" contype="0" conaffinity="0" rgba="0.3 0.5 0.8 1"/>
    <joint type="hinge" axis="0 -1 0"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.01" rgba="0.8 0.8 0.8 1"/>
    <!-- L1: base column, 3 kg, 0.5 m tall, radius 0.05 m, yawing about z.
         Drawn at joint1 = ref = -30 deg. -->
    <body name="base" axisangle="0 0 1 -30">
      <joint name="joint1" axis="0 0 1" ref="-30" range="-170 170"/>
      <!-- I_zz = 3*0.05^2/2 = 0.00375; I_xx = I_yy = 3*(3*0.05^2 + 0.5^2)/12 = 0.064375 -->
      <inertial pos="0 0 0.25" mass="3" diaginertia="0.064375 0.064375 0.00375"/>
      <geom fromto="0 0 0 0 0 0.5" size="0.05" rgba="0.5 0.5 0.5 1"/>
      <!-- L2: upper arm, 2 kg, 0.5 m along +x, centre of mass mid-link.
           Drawn at joint2 = ref = -30 deg (30 deg below the horizontal). -->
      <body name="upper_arm" pos="0 0 0.5" axisangle="0 -1 0 -30">
        <joint name="joint2" ref="-30" range="-60 60"/>
        <!-- I_xx = 2*0.025^2/2 = 0.000625; I_yy = I_zz = 2*(3*0.025^2 + 0.5^2)/12 -->
        <inertial pos="0.25 0 0" mass="2" diaginertia="0.000625 0.04197916666666667 0.04197916666666667"/>
        <geom fromto="0 0 0 0.5 0 0"/>
        <!-- L4: crank, 1 kg, 0.15 m, its tip at -x of its own frame, centre
             of mass mid-crank.  Drawn at joint3 = ref = 120 deg, i.e. the
             crank hangs straight down (absolute pitch -30 + 120 + 180 = 270 deg). -->
        <body name="crank" axisangle="0 -1 0 120">
          <joint name="joint3" ref="120" range="15 165"/>
          <!-- I_xx = 1*0.025^2/2 = 0.0003125; I_yy = I_zz = 1*(3*0.025^2 + 0.15^2)/12 -->
          <inertial pos="-0.075 0 0" mass="1" diaginertia="0.0003125 0.00203125 0.00203125"/>
          <geom fromto="0 0 0 -0.15 0 0" rgba="0.8 0.4 0.3 1"/>
          <!-- Coupler, 0.5 kg, 0.5 m (= L2) along +x from the crank tip.
               Drawn at coupler = ref = -120 deg, parallel to L2. -->
          <body name="coupler" pos="-0.15 0 0" axisangle="0 -1 0 -120">
            <joint name="coupler" ref="-120"/>
            <!-- I_xx = 0.5*0.025^2/2 = 0.00015625; I_yy = I_zz = 0.5*(3*0.025^2 + 0.5^2)/12 -->
            <inertial pos="0.25 0 0" mass="0.5" diaginertia="0.00015625 0.010494791666666668 0.010494791666666668"/>
            <geom fromto="0 0 0 0.5 0 0" rgba="0.8 0.4 0.3 1"/>
          </body>
        </body>
        <!-- L3: forearm, 1.5 kg, from its rear point at -0.15 m (the coupler
             joint) to the tip at +0.5 m; uniform, so the centre of mass is at
             +0.175 m.  Drawn at elbow = ref = 120 deg (pointing straight up). -->
        <body name="forearm" pos="0.5 0 0" axisangle="0 -1 0 120">
          <joint name="elbow" ref="120"/>
          <!-- I_xx = 1.5*0.025^2/2 = 0.00046875; I_yy = I_zz = 1.5*(3*0.025^2 + 0.65^2)/12 -->
          <inertial pos="0.175 0 0" mass="1.5" diaginertia="0.00046875 0.053046875000000014 0.053046875000000014"/>
          <geom fromto="-0.15 0 0 0.5 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <!-- The coupler-forearm joint: the coupler tip (0.5 0 0 in the coupler
         frame) stays on the forearm's rear point; MuJoCo computes that point
         in the forearm frame from qpos0, giving (-0.15, 0, 0). -->
    <connect name="coupler_forearm" body1="coupler" body2="forearm" anchor="0.5 0 0"/>
  </equality>
  <actuator>
    <!-- Joints 1-3 are driven; ctrl is the joint torque in N m. -->
    <motor name="joint1" joint="joint1" gear="1"/>
    <motor name="joint2" joint="joint2" gear="1"/>
    <motor name="joint3" joint="joint3" gear="1"/>
  </actuator>
  <keyframe>
    <!-- Start pose in radians, qpos order joint1, joint2, joint3, coupler,
         elbow: (-30, -30, 120, -120, 120) deg.  Equal to qpos0. -->
    <key name="start" qpos="-0.5235987755982988 -0.5235987755982988 2.0943951023931953 -2.0943951023931953 2.0943951023931953"/>
  </keyframe>
</mujoco>
