<mujoco model="fixed_mesh_arm">
  <!-- Test model for third-party MJCF: an arm on a mount fixed to a table (no free joint), built from
       mesh geoms given inline, among static scenery (a floor, a wall behind the arm, a table under it)
       that must never show in a silhouette. The upper arm and the forearm share the mesh "link", so they
       can be scaled alike only. Units: metres. -->
  <compiler angle="degree" autolimits="true"/>
  <asset>
    <!-- a tapered square prism along +z, 0.24 long: the upper arm and, reused, the forearm -->
    <mesh name="link"
          vertex="-0.03 -0.03 0  0.03 -0.03 0  0.03 0.03 0  -0.03 0.03 0
                  -0.02 -0.02 0.24  0.02 -0.02 0.24  0.02 0.02 0.24  -0.02 0.02 0.24"
          face="0 2 1  0 3 2  4 5 6  4 6 7  0 1 5  0 5 4  1 2 6  1 6 5  2 3 7  2 7 6  3 0 4  3 4 7"/>
    <!-- a flat wedge: the hand, thick at the wrist and thin at the tip -->
    <mesh name="paddle"
          vertex="-0.05 -0.02 0  0.05 -0.02 0  0.05 0.02 0  -0.05 0.02 0  -0.04 -0.005 0.12  0.04 -0.005 0.12
                  0.04 0.005 0.12  -0.04 0.005 0.12"
          face="0 2 1  0 3 2  4 5 6  4 6 7  0 1 5  0 5 4  1 2 6  1 6 5  2 3 7  2 7 6  3 0 4  3 4 7"/>
    <!-- an octahedron: the shoulder joint's housing -->
    <mesh name="knuckle" vertex="0.045 0 0  -0.045 0 0  0 0.045 0  0 -0.045 0  0 0 0.045  0 0 -0.045"
          face="0 2 4  2 1 4  1 3 4  3 0 4  2 0 5  1 2 5  3 1 5  0 3 5"/>
  </asset>
  <default><geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/><joint armature="0.01" damping="0.5"/></default>
  <worldbody>
    <light pos="0 -1 2" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.4 0.4 0.4 1"/>
    <geom name="wall" type="box" pos="0 0.6 0.9" size="1.5 0.02 0.9" rgba="0.9 0.9 0.85 1"/>
    <geom name="table" type="box" pos="0 0 0.35" size="0.4 0.3 0.35" rgba="0.5 0.35 0.2 1"/>
    <body name="mount" pos="0 0 0.7" euler="0 0 40">
      <!-- no joint: the mount is welded to the world, scenery like the table it stands on -->
      <geom name="mount" type="cylinder" size="0.06 0.02" pos="0 0 0.02"/>
      <body name="upper_arm" pos="0 0 0.08" euler="20 0 0">
        <joint name="shoulder_yaw" axis="0 0 1" range="-90 90"/>
        <joint name="shoulder_pitch" axis="1 0 0" range="-60 60"/>
        <geom name="knuckle" type="mesh" mesh="knuckle"/>
        <geom name="upper_arm" type="mesh" mesh="link"/>
        <body name="forearm" pos="0 0 0.24" euler="-60 0 0">
          <joint name="elbow" axis="1 0 0" range="-100 100"/>
          <geom name="forearm" type="mesh" mesh="link" euler="0 0 45"/>
          <body name="hand" pos="0 0 0.24" euler="-30 0 30">
            <joint name="wrist_flex" axis="1 0 0" range="-70 70"/>
            <joint name="wrist_twist" axis="0 0 1" range="-90 90"/>
            <geom name="hand" type="mesh" mesh="paddle"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
