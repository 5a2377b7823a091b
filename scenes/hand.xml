<mujoco model="silenv_right_hand">
  <!-- Right human hand for silhouette tracking: 21 DOF = free joint (6) + per finger abduction,
       first and second flexion; the third flexion follows 2/3 of the second (equality below).
       Frame: fingers along +z, palm facing -y (towards the front camera), thumb on the +x side.
       Units: metres, degrees. Only kinematics and geometry matter: there is no physics here. -->
  <compiler angle="degree" autolimits="true"/>
  <option gravity="0 0 0"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <joint type="hinge" damping="0.1" armature="0.001"/>
    <geom contype="0" conaffinity="0" density="1000" rgba="0.85 0.65 0.55 1"/>
    <site size="0.002" rgba="1 0 0 1" group="4"/>
  </default>
  <worldbody>
    <light pos="0 -0.6 0.6" dir="0 1 -1"/>
    <body name="palm" pos="0 0 0">
      <freejoint name="root"/>
      <geom name="palm" type="box" pos="0 0 0.045" size="0.0425 0.0125 0.040"/>
      <geom name="palm_heel" type="capsule" fromto="-0.030 0 0.012 0.030 0 0.012" size="0.0125"/>
      <geom name="wrist" type="capsule" fromto="0 0 -0.035 0 0 0.002" size="0.022"/>
      <site name="wrist" pos="0 0 0"/>
      <body name="thumb1" pos="0.03 -0.006 0.02" euler="0 45 -50">
        <joint name="thumb_abd" axis="0 1 0" range="-25 35"/>
        <joint name="thumb_flex1" axis="1 0 0" range="-15 60"/>
        <geom name="thumb1" type="capsule" fromto="0 0 0 0 0 0.042" size="0.0095"/>
        <body name="thumb2" pos="0 0 0.042">
          <joint name="thumb_flex2" axis="1 0 0" range="0 80"/>
          <geom name="thumb2" type="capsule" fromto="0 0 0 0 0 0.032" size="0.0090"/>
          <body name="thumb3" pos="0 0 0.032">
            <joint name="thumb_flex3" axis="1 0 0" range="0.0 53.3"/>
            <geom name="thumb3" type="capsule" fromto="0 0 0 0 0 0.0185" size="0.0086"/>
            <site name="thumb_tip" pos="0 0 0.027"/>
          </body>
        </body>
      </body>
      <body name="index1" pos="0.029 0 0.085" euler="0 0 0">
        <joint name="index_abd" axis="0 1 0" range="-20 20"/>
        <joint name="index_flex1" axis="1 0 0" range="-10 90"/>
        <geom name="index1" type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
        <body name="index2" pos="0 0 0.04">
          <joint name="index_flex2" axis="1 0 0" range="0 100"/>
          <geom name="index2" type="capsule" fromto="0 0 0 0 0 0.024" size="0.0076"/>
          <body name="index3" pos="0 0 0.024">
            <joint name="index_flex3" axis="1 0 0" range="0.0 66.7"/>
            <geom name="index3" type="capsule" fromto="0 0 0 0 0 0.0118" size="0.0072"/>
            <site name="index_tip" pos="0 0 0.019"/>
          </body>
        </body>
      </body>
      <body name="middle1" pos="0.0095 0 0.087" euler="0 0 0">
        <joint name="middle_abd" axis="0 1 0" range="-15 15"/>
        <joint name="middle_flex1" axis="1 0 0" range="-10 90"/>
        <geom name="middle1" type="capsule" fromto="0 0 0 0 0 0.045" size="0.0082"/>
        <body name="middle2" pos="0 0 0.045">
          <joint name="middle_flex2" axis="1 0 0" range="0 100"/>
          <geom name="middle2" type="capsule" fromto="0 0 0 0 0 0.027" size="0.0078"/>
          <body name="middle3" pos="0 0 0.027">
            <joint name="middle_flex3" axis="1 0 0" range="0.0 66.7"/>
            <geom name="middle3" type="capsule" fromto="0 0 0 0 0 0.0126" size="0.0074"/>
            <site name="middle_tip" pos="0 0 0.02"/>
          </body>
        </body>
      </body>
      <body name="ring1" pos="-0.01 0 0.085" euler="0 0 0">
        <joint name="ring_abd" axis="0 1 0" range="-15 15"/>
        <joint name="ring_flex1" axis="1 0 0" range="-10 90"/>
        <geom name="ring1" type="capsule" fromto="0 0 0 0 0 0.042" size="0.0078"/>
        <body name="ring2" pos="0 0 0.042">
          <joint name="ring_flex2" axis="1 0 0" range="0 100"/>
          <geom name="ring2" type="capsule" fromto="0 0 0 0 0 0.026" size="0.0074"/>
          <body name="ring3" pos="0 0 0.026">
            <joint name="ring_flex3" axis="1 0 0" range="0.0 66.7"/>
            <geom name="ring3" type="capsule" fromto="0 0 0 0 0 0.0120" size="0.0070"/>
            <site name="ring_tip" pos="0 0 0.019"/>
          </body>
        </body>
      </body>
      <body name="little1" pos="-0.0285 0 0.078" euler="0 0 0">
        <joint name="little_abd" axis="0 1 0" range="-20 20"/>
        <joint name="little_flex1" axis="1 0 0" range="-10 90"/>
        <geom name="little1" type="capsule" fromto="0 0 0 0 0 0.033" size="0.0068"/>
        <body name="little2" pos="0 0 0.033">
          <joint name="little_flex2" axis="1 0 0" range="0 100"/>
          <geom name="little2" type="capsule" fromto="0 0 0 0 0 0.019" size="0.0065"/>
          <body name="little3" pos="0 0 0.019">
            <joint name="little_flex3" axis="1 0 0" range="0.0 66.7"/>
            <geom name="little3" type="capsule" fromto="0 0 0 0 0 0.0109" size="0.0061"/>
            <site name="little_tip" pos="0 0 0.017"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <!-- third phalanx = 2/3 of the second: q3 = 0 + 0.6666667 * q2 (MuJoCo polycoef semantics) -->
    <joint joint1="thumb_flex3" joint2="thumb_flex2" polycoef="0 0.6666667 0 0 0"/>
    <joint joint1="index_flex3" joint2="index_flex2" polycoef="0 0.6666667 0 0 0"/>
    <joint joint1="middle_flex3" joint2="middle_flex2" polycoef="0 0.6666667 0 0 0"/>
    <joint joint1="ring_flex3" joint2="ring_flex2" polycoef="0 0.6666667 0 0 0"/>
    <joint joint1="little_flex3" joint2="little_flex2" polycoef="0 0.6666667 0 0 0"/>
  </equality>
</mujoco>
