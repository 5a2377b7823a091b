<mujoco model="mixed_mesh">
  <!-- Test model for the renderers and the compiled kinematics: every geom type the 'fast' backend draws
       (sphere, capsule, ellipsoid, cylinder, box, a convex and a non-convex mesh), on free, ball, hinge and
       slide joints, with a joint equality. Units: metres. -->
  <compiler angle="degree" autolimits="true"/>
  <asset>
    <!-- an L-shaped prism: not convex, so its silhouette needs real triangles -->
    <mesh name="ell"
          vertex="0 0 0  0.06 0 0  0.06 0.02 0  0.02 0.02 0  0.02 0.07 0  0 0.07 0
                  0 0 0.02  0.06 0 0.02  0.06 0.02 0.02  0.02 0.02 0.02  0.02 0.07 0.02  0 0.07 0.02"
          face="0 2 1  0 3 2  0 5 3  3 5 4  6 7 8  6 8 9  6 9 11  9 10 11
                0 1 7  0 7 6  1 2 8  1 8 7  2 3 9  2 9 8  3 4 10  3 10 9  4 5 11  4 11 10  5 0 6  5 6 11"/>
    <mesh name="tetra" vertex="0 0 0  0.04 0 0  0 0.04 0  0 0 0.04"/>
  </asset>
  <default><geom contype="0" conaffinity="0" rgba="0.8 0.6 0.5 1"/><joint armature="0.001"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="base" pos="0 0 0.1">
      <freejoint name="root"/>
      <geom name="base_box" type="box" size="0.03 0.02 0.015"/>
      <body name="arm" pos="0.03 0 0.02">
        <joint name="shoulder" type="ball" range="0 80"/>
        <geom name="arm_capsule" type="capsule" fromto="0 0 0 0 0 0.08" size="0.012"/>
        <body name="forearm" pos="0 0 0.08">
          <joint name="elbow" axis="0 1 0" range="-90 90"/>
          <joint name="wrist" axis="0 1 0" range="-60 60"/>
          <geom name="forearm_cylinder" type="cylinder" fromto="0 0 0 0 0 0.06" size="0.01"/>
          <geom name="hand_ellipsoid" type="ellipsoid" pos="0 0 0.08" size="0.015 0.01 0.025"/>
          <geom name="tip_sphere" pos="0 0 0.11" size="0.008"/>
        </body>
      </body>
      <body name="slider" pos="-0.03 0 0">
        <joint name="slide" type="slide" axis="1 0 0" range="-0.04 0.04"/>
        <geom name="ell" type="mesh" mesh="ell" euler="20 -30 10"/>
        <body name="tip" pos="-0.02 0 0.03">
          <joint name="tilt" axis="1 0 0" range="-45 45"/>
          <geom name="tetra" type="mesh" mesh="tetra"/>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="wrist" joint2="elbow" polycoef="0 0.5 0 0 0"/>
  </equality>
</mujoco>
