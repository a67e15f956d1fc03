<mujoco><worldbody>
<body name="a" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2"><freejoint name="root"/>
  <body name="b" pos="0.3 0 0" euler="10 20 30"><joint name="h1" type="hinge" axis="0 1 0" pos="0.05 0 0"/><joint name="s1" type="slide" axis="1 1 0"/>
     <geom size="0.1"/>
     <body name="c" pos="0 0.2 0"><joint name="ball" type="ball" pos="0 0.1 0"/><geom size="0.05"/>
        <body name="d" pos="0 0 0.1"><joint name="h2" type="hinge" axis="1 0 0" ref="0.3"/><joint name="h3" axis="0 0 1" pos="0.01 0.02 0"/><geom size="0.02"/></body>
     </body>
  </body>
  <body name="e" pos="-0.2 0 0"><geom size="0.03"/></body>
</body>
<body name="f" pos="1 1 1"><joint name="h4" axis="0 1 0"/><geom size="0.1"/></body>
</worldbody>
<equality><joint joint1="h3" joint2="h2" polycoef="0.1 0.5 0.2 0 0"/></equality>
</mujoco>