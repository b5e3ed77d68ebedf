<!-- The world the robot stands in: floor, light, sky. The robot is attached to this
     spec at run time by server/robot/model_loading.py. Collision bits: the world has
     contype=1 conaffinity=3, robot geoms contype=2 conaffinity=1, so the robot
     collides with the world and objects but never with itself, and objects collide
     with the floor and each other. -->
<mujoco model="balance_lab">
  <compiler angle="radian" autolimits="true"/>
  <!-- noslip_iterations: MuJoCo's friction is soft, so a sticking foot still creeps;
       under a steady yaw moment the soles turned 0.081 deg/s per 7.4 N·m with 3
       iterations (TALOS fell after 15-60 s), 0.006 deg/s with 20, at no extra cost
       per step (docs/design-notes.md, "Foot creep"). -->
  <option timestep="0.001" integrator="implicitfast" cone="pyramidal" noslip_iterations="20" gravity="0 0 -9.81"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86"
             rgb2="0.72 0.74 0.77" width="512" height="512" mark="edge"
             markrgb="0.6 0.62 0.65"/>
    <material name="floor" texture="grid" texrepeat="10 10" reflectance="0.05"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"
          contype="1" conaffinity="3" friction="1.0 0.005 0.0001"/>
  </worldbody>
</mujoco>
