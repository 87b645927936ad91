<mujoco model="planar4r">
  <!-- Planar 4R lab arm of the Institute of Solid Mechanics (paper §5) and its circular obstacle.
       Numbers and corrections: models/README.md. -->
  <compiler angle="radian" autolimits="true"/>

  <!-- Physics at 2 ms (25 steps per 50 ms reference step; implicitfast treats joint and servo damping
       implicitly). simulate.py feeds the servos the discrete-time inverse dynamics of the reference path,
       so the executed tool stays ~2 um / 0.002 deg from it (1 ms: 0.5 um; 5 ms: 0.02 mm / 0.02 deg), and a
       6 s rollout verified at every step runs ~100x realtime on one core (1 ms: ~50x). -->
  <option timestep="0.002" integrator="implicitfast"/>

  <visual>
    <global offwidth="1920" offheight="1080"/>
    <!-- No MSAA and no shadow map: 5 ms instead of 80 ms a frame on a CPU renderer. -->
    <quality offsamples="0" shadowsize="0"/>
    <!-- Dim enough that the light table does not saturate to white and the grey obstacle stands out. -->
    <headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3" specular="0.05 0.05 0.05"/>
  </visual>

  <default>
    <default class="planar4r">
      <joint type="hinge" axis="0 0 1" damping="0.01" armature="0.002"/>
      <!-- Servo stiffness for when the feed-forward's model is wrong: with the inertia in it off by 25 %,
           kp = 400 keeps 8-degree-a-step motions within 0.3 mm / 0.07 deg of their path (kp = 80: 0.9 mm /
           0.22 deg, out of spec). dampratio 2.5: overdamped (1 is underdamped on this chain);
           omega * timestep <= 0.9, stable. Joint damping and armature (motor inertia) as in the foundation. -->
      <position kp="400" dampratio="2.5"/>
      <site type="sphere" size="0.004" group="3"/>
      <default class="link">
        <!-- Links collide with the obstacle only (contype 1 meets its conaffinity 1), never with each other. -->
        <geom type="capsule" size="0.005" contype="1" conaffinity="0" density="2700" rgba="0.25 0.45 0.8 1"/>
      </default>
      <default class="tool">
        <!-- The tool rides on the contour by design: no contact force with anything. -->
        <geom type="capsule" size="0.005" contype="0" conaffinity="0" density="2700" rgba="0.9 0.5 0.1 1"/>
      </default>
      <default class="ccp">
        <site rgba="0.9 0.1 0.1 1" group="2"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Orthographic top view; fovy is the vertical extent [m]: the whole contour task with room for the overlay. -->
    <camera name="top" pos="0.11 0.01 1" xyaxes="1 0 0 0 1 0" projection="orthographic" fovy="0.4"/>
    <light name="sun" pos="0 0 2" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.3 0.3 0.3"
           specular="0.1 0.1 0.1"/>
    <geom name="table" type="plane" pos="0 0 -0.02" size="0.5 0.5 0.01" rgba="0.93 0.93 0.9 1"
          contype="0" conaffinity="0"/>

    <!-- Obstacle: circle r = 0.03 m at (0.2, 0) (the paper prints (0, 0.2); see models/README.md).
         Tall, so that MuJoCo's penetration normals stay in the plane. -->
    <geom name="obstacle" type="cylinder" pos="0.2 0 0" size="0.03 0.1" contype="0" conaffinity="1"
          rgba="0.55 0.55 0.55 0.8"/>

    <body name="link1" childclass="planar4r">
      <joint name="joint1"/>
      <geom name="link1" class="link" fromto="0 0 0 0.12 0 0"/>
      <body name="link2" pos="0.12 0 0">
        <joint name="joint2"/>
        <geom name="link2" class="link" fromto="0 0 0 0.12 0 0"/>
        <site name="ccp1" class="ccp" pos="0.06 0 0"/>
        <body name="link3" pos="0.12 0 0">
          <joint name="joint3"/>
          <geom name="link3" class="link" fromto="0 0 0 0.10 0 0"/>
          <site name="ccp2" class="ccp" pos="0.05 0 0"/>
          <body name="link4" pos="0.10 0 0">
            <joint name="joint4"/>
            <!-- Ends one capsule radius short of the tip, so its rounded end reaches the tool tip. -->
            <geom name="link4" class="tool" fromto="0 0 0 0.045 0 0"/>
            <site name="ee" pos="0.05 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="joint1" joint="joint1" class="planar4r"/>
    <position name="joint2" joint="joint2" class="planar4r"/>
    <position name="joint3" joint="joint3" class="planar4r"/>
    <position name="joint4" joint="joint4" class="planar4r"/>
  </actuator>

  <custom>
    <!-- The contour task of eq. 25: alpha0 = 0, phi0 = 5 pi, 3 degree steps, n_g = 120. -->
    <numeric name="contour_alpha0" data="0"/>
    <numeric name="contour_phi0" data="15.707963267948966"/>
    <numeric name="contour_step" data="0.05235987755982989"/>
    <numeric name="contour_steps" data="120"/>
  </custom>

  <keyframe>
    <key name="home" qpos="0.72 5.49 5.55 3.93" ctrl="0.72 5.49 5.55 3.93"/>
  </keyframe>
</mujoco>
