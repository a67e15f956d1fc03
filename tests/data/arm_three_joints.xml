<!-- A two-segment arm for track-gs tests: a shoulder hinge, an elbow hinge, and a forearm
     rotation about its own long axis made visible by a fin on the forearm. Metres. -->
<mujoco model="test_arm">
  <worldbody>
    <body name="upper" pos="0 0 1">
      <joint name="shoulder" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.04" rgba="0.8 0.3 0.2 1"/>
      <body name="forearm" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-2 2"/>
        <joint name="pronation" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 0.28 0 0" size="0.035" rgba="0.2 0.4 0.8 1"/>
        <geom type="box" pos="0.15 0 0.075" size="0.1 0.01 0.04" rgba="0.95 0.85 0.2 1"/>
        <geom type="box" pos="0.15 0.06 0" size="0.06 0.03 0.01" rgba="0.1 0.1 0.1 1"/>
        <geom type="sphere" pos="0.3 0 0" size="0.045" rgba="0.3 0.7 0.3 1"/>
        <geom type="cylinder" pos="0.2 0 0" size="0.1 0.01" rgba="0 0 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
