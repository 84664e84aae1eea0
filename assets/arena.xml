<!--
  The leaps_mj arena: a unit square walled on four sides, a central square obstacle, four goal
  corners and a planar unicycle. This file is the one source of truth for the arena's geometry:
  leaps_mj.sim.arena.Layout reads every size and position below from the compiled model.

  Units: arena units (the square is [0, 1]^2), seconds, radians.
  Motion: the env drives the joint velocities; Euler steps of 0.01 s integrate them exactly in free
  space. Contacts are frictionless (condim 1): a disc that meets a wall at an angle slides along it
  with its yaw unchanged. Contacts stop the body dead: solref="-0.001 -100" is the direct form
  (stiffness, damping), damping 100 = 1 / timestep removes the normal velocity within one substep
  and the near-zero stiffness leaves no spring to push back; diagexact (the exact constraint
  diagonal, not the approximation) makes that removal exact, where the approximation left a 0.3%
  bounce-back.
-->
<mujoco model="leaps_mj_arena">
  <compiler angle="radian" autolimits="true"/>

  <!-- No gravity: the agent lives in the plane. diagexact: see the header. -->
  <option timestep="0.01" gravity="0 0 0" integrator="Euler">
    <flag diagexact="enable"/>
  </option>

  <!-- Fast offscreen rendering on llvmpipe: no shadows, no multisampling. -->
  <visual>
    <global offwidth="512" offheight="512"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.6 0.6 0.6" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
  </visual>

  <default>
    <geom condim="1" contype="1" conaffinity="1" solref="-0.001 -100" solimp="0.99 0.99 0.001"/>
    <default class="wall">
      <geom type="box" rgba="0.35 0.35 0.4 1"/>
    </default>
    <default class="obstacle">
      <geom type="box" rgba="0.75 0.25 0.2 1"/>
    </default>
    <default class="goal">
      <site type="box" size="0.1 0.1 0.001" rgba="0.2 0.7 0.3 0.25"/>
    </default>
  </default>

  <worldbody>
    <!-- Orthographic top view: fovy is the visible height in arena units (walls included). -->
    <camera name="top" mode="fixed" projection="orthographic" fovy="1.1" pos="0.5 0.5 2"
            xyaxes="1 0 0 0 1 0"/>
    <light name="sun" directional="true" castshadow="false" pos="0.5 0.5 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0.6 0.6 0.01" pos="0.5 0.5 0" rgba="0.92 0.92 0.9 1"
          contype="0" conaffinity="0"/>

    <!-- Walls: inner faces on x = 0, x = 1, y = 0, y = 1; 0.1 thick, so nothing tunnels. -->
    <body name="walls">
      <geom name="wall_left" class="wall" pos="-0.05 0.5 0.025" size="0.05 0.6 0.025"/>
      <geom name="wall_right" class="wall" pos="1.05 0.5 0.025" size="0.05 0.6 0.025"/>
      <geom name="wall_bottom" class="wall" pos="0.5 -0.05 0.025" size="0.6 0.05 0.025"/>
      <geom name="wall_top" class="wall" pos="0.5 1.05 0.025" size="0.6 0.05 0.025"/>
    </body>

    <!-- Obstacles: axis-aligned boxes, [0.4, 0.6]^2. Variants add geoms to this body. -->
    <body name="obstacles">
      <geom name="obstacle" class="obstacle" pos="0.5 0.5 0.025" size="0.1 0.1 0.025"/>
    </body>

    <!-- Goal corners, visual only (sites never collide); a site's half-size is the goal region's. -->
    <body name="goals">
      <site name="goal_00" class="goal" pos="0 0 0.001"/>
      <site name="goal_01" class="goal" pos="0 1 0.001"/>
      <site name="goal_10" class="goal" pos="1 0 0.001"/>
      <site name="goal_11" class="goal" pos="1 1 0.001"/>
    </body>

    <!-- The episode's goal, placed by the env through mocap_pos (data, not a model edit). -->
    <body name="goal" mocap="true" pos="1 1 0.002">
      <site name="goal" class="goal" rgba="0.1 0.8 0.2 0.6"/>
    </body>

    <!-- The unicycle: qpos = (x, y, theta). Its collision shape is a sphere of radius 0.02 centred
         at the walls' mid-height, so its cut by the plane is the agent's disc; sphere-box contacts
         are one analytic contact (a cylinder gives two, through the general convex collider). The
         explicit inertial puts the centre of mass on the yaw axis. -->
    <body name="agent" pos="0 0 0.025">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.001 0.001 0.001"/>
      <geom name="agent" type="sphere" size="0.02" rgba="0.15 0.35 0.85 1"/>
      <site name="heading" type="box" pos="0.012 0 0.021" size="0.01 0.003 0.001" rgba="1 1 1 1"/>
      <!-- The probes' rays (BLOCKED_AHEAD, BLOCKED_LEFT, BLOCKED_RIGHT): each site sits at the
           agent's centre, at the walls' mid-height (the floor is never hit), its z axis along
           the ray in the plane: the heading, and the heading turned by the side angle to each
           side. leaps_mj reads the angles from here. Invisible: the videos draw the rays. -->
      <site name="probe_ahead" zaxis="1 0 0" size="0.001" rgba="0 0 0 0"/>
      <site name="probe_left" zaxis="0.866025403784439 0.5 0" size="0.001" rgba="0 0 0 0"/>
      <site name="probe_right" zaxis="0.866025403784439 -0.5 0" size="0.001" rgba="0 0 0 0"/>
    </body>
  </worldbody>

  <sensor>
    <contact name="touch_obstacle" geom1="agent" body2="obstacles" data="found"/>
    <contact name="touch_wall" geom1="agent" body2="walls" data="found"/>
    <!-- Distance along each probe's ray to the first geom surface, -1 when it hits none; the
         agent's own geom is left out (a rangefinder ignores its site's body). No cutoff. -->
    <rangefinder name="ray_ahead" site="probe_ahead"/>
    <rangefinder name="ray_left" site="probe_left"/>
    <rangefinder name="ray_right" site="probe_right"/>
  </sensor>
</mujoco>
