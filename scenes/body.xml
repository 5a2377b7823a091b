<mujoco model="silenv_body">
  <!-- Adult human body (about 1.75 m) for silhouette tracking: 28 DOF = free joint (6), trunk 3, head 3,
       each arm 3 (shoulder) + 1 (elbow), each leg 3 (hip) + 1 (knee). Frame: z up, the person faces -y
       (towards the front camera), their left is +x. Units: metres, degrees. Kinematics only. -->
  <compiler angle="degree" autolimits="true"/>
  <option gravity="0 0 0"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default>
    <joint type="hinge" damping="1" armature="0.01"/>
    <geom contype="0" conaffinity="0" density="1000" rgba="0.7 0.6 0.5 1"/>
    <site size="0.01" rgba="1 0 0 1" group="4"/>
  </default>
  <worldbody>
    <light pos="0 -3 4" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="5 5 0.1" rgba="0.3 0.3 0.3 1"/>
    <body name="pelvis" pos="0 0 0.97">
      <freejoint name="root"/>
      <geom name="pelvis" type="capsule" fromto="-0.07 0 0.0 0.07 0 0.0" size="0.10"/>
      <body name="torso" pos="0 0 0.08">
        <joint name="trunk_flex" axis="1 0 0" range="-30 90"/>
        <joint name="trunk_lat" axis="0 1 0" range="-35 35"/>
        <joint name="trunk_rot" axis="0 0 1" range="-45 45"/>
        <geom name="abdomen" type="capsule" fromto="-0.05 0 0.09 0.05 0 0.09" size="0.10"/>
        <geom name="chest" type="capsule" fromto="-0.075 0 0.28 0.075 0 0.28" size="0.115"/>
        <body name="head" pos="0 0 0.43">
          <joint name="head_flex" axis="1 0 0" range="-50 60"/>
          <joint name="head_lat" axis="0 1 0" range="-40 40"/>
          <joint name="head_rot" axis="0 0 1" range="-70 70"/>
          <geom name="neck" type="capsule" fromto="0 0 -0.04 0 0 0.07" size="0.05"/>
          <geom name="head" type="ellipsoid" pos="0 -0.01 0.15" size="0.08 0.095 0.11"/>
          <site name="head_top" pos="0 -0.01 0.26"/>
        </body>
        <body name="left_upper_arm" pos="0.19 0 0.35">
          <joint name="left_shoulder_flex" axis="-1 0 0" range="-60 180"/>
          <joint name="left_shoulder_abd" axis="0 -1 0" range="-30 170"/>
          <joint name="left_shoulder_rot" axis="0 0 1" range="-90 90"/>
          <geom name="left_upper_arm" type="capsule" fromto="0 0 0 0 0 -0.27" size="0.045"/>
          <body name="left_forearm" pos="0 0 -0.29">
            <joint name="left_elbow" axis="-1 0 0" range="0 145"/>
            <geom name="left_forearm" type="capsule" fromto="0 0 0 0 0 -0.24" size="0.036"/>
            <geom name="left_hand" type="ellipsoid" pos="0 0 -0.33" size="0.022 0.045 0.085"/>
            <site name="left_wrist" pos="0 0 -0.26"/>
            <site name="left_fingertips" pos="0 0 -0.42"/>
          </body>
        </body>
        <body name="right_upper_arm" pos="-0.19 0 0.35">
          <joint name="right_shoulder_flex" axis="-1 0 0" range="-60 180"/>
          <joint name="right_shoulder_abd" axis="0 1 0" range="-30 170"/>
          <joint name="right_shoulder_rot" axis="0 0 -1" range="-90 90"/>
          <geom name="right_upper_arm" type="capsule" fromto="0 0 0 0 0 -0.27" size="0.045"/>
          <body name="right_forearm" pos="0 0 -0.29">
            <joint name="right_elbow" axis="-1 0 0" range="0 145"/>
            <geom name="right_forearm" type="capsule" fromto="0 0 0 0 0 -0.24" size="0.036"/>
            <geom name="right_hand" type="ellipsoid" pos="0 0 -0.33" size="0.022 0.045 0.085"/>
            <site name="right_wrist" pos="0 0 -0.26"/>
            <site name="right_fingertips" pos="0 0 -0.42"/>
          </body>
        </body>
      </body>
      <body name="left_thigh" pos="0.09 0 -0.06">
        <joint name="left_hip_flex" axis="-1 0 0" range="-30 120"/>
        <joint name="left_hip_abd" axis="0 -1 0" range="-30 45"/>
        <joint name="left_hip_rot" axis="0 0 1" range="-40 40"/>
        <geom name="left_thigh" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.07"/>
        <body name="left_shank" pos="0 0 -0.43">
          <joint name="left_knee" axis="1 0 0" range="0 140"/>
          <geom name="left_shank" type="capsule" fromto="0 0 0 0 0 -0.38" size="0.05"/>
          <geom name="left_foot" type="box" pos="0 -0.05 -0.445" size="0.045 0.12 0.03"/>
          <site name="left_ankle" pos="0 0 -0.42"/>
          <site name="left_toe" pos="0 -0.17 -0.46"/>
        </body>
      </body>
      <body name="right_thigh" pos="-0.09 0 -0.06">
        <joint name="right_hip_flex" axis="-1 0 0" range="-30 120"/>
        <joint name="right_hip_abd" axis="0 1 0" range="-30 45"/>
        <joint name="right_hip_rot" axis="0 0 -1" range="-40 40"/>
        <geom name="right_thigh" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.07"/>
        <body name="right_shank" pos="0 0 -0.43">
          <joint name="right_knee" axis="1 0 0" range="0 140"/>
          <geom name="right_shank" type="capsule" fromto="0 0 0 0 0 -0.38" size="0.05"/>
          <geom name="right_foot" type="box" pos="0 -0.05 -0.445" size="0.045 0.12 0.03"/>
          <site name="right_ankle" pos="0 0 -0.42"/>
          <site name="right_toe" pos="0 -0.17 -0.46"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
