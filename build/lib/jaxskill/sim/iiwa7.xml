<mujoco model="iiwa7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler">
    <flag contact="disable"/>
  </option>
  <default>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.6 0.65 0.7 1"/>
    <joint type="hinge" axis="0 0 1" limited="false"/>
  </default>
  <worldbody>
    <geom name="base" type="cylinder" size="0.07 0.04" pos="0 0 0.04" rgba="0.3 0.3 0.3 1"/>
    <body name="link1" pos="0 0 0" quat="1 0 0 0">
      <joint name="j1" damping="1" armature="0.3"/>
      <inertial pos="0 -0.12 0.31" mass="3.4525" diaginertia="0.0374884 0.0374884 0.00845863"/>
      <geom fromto="0 0 0 0 0 0.34" size="0.07"/>
      <body name="link2" pos="0 0 0.34" quat="0.707107 -0.707107 0 0">
        <joint name="j2" damping="1" armature="0.3"/>
        <inertial pos="0 -0.06 -0.04" mass="3.4821" diaginertia="0.009953 0.009953 0.00853115"/>
        <body name="link3" pos="0 0 0" quat="0.707107 0.707107 0 0">
          <joint name="j3" damping="0.8" armature="0.2"/>
          <inertial pos="0 0.13 0.43" mass="4.05623" diaginertia="0.0577337 0.0577337 0.00730121"/>
          <geom fromto="0 0 0 0 0 0.4" size="0.06"/>
          <body name="link4" pos="0 0 0.4" quat="0.707107 0.707107 0 0">
            <joint name="j4" damping="0.8" armature="0.2"/>
            <inertial pos="0 0.07 -0.04" mass="3.4822" diaginertia="0.00731262 0.00731262 0.00626796"/>
            <body name="link5" pos="0 0 0" quat="0.707107 -0.707107 0 0">
              <joint name="j5" damping="0.5" armature="0.1"/>
              <inertial pos="0 -0.12 0.43" mass="2.1633" diaginertia="0.03048 0.03048 0.00327199"/>
              <geom fromto="0 0 0 0 0 0.4" size="0.055"/>
              <body name="link6" pos="0 0 0.4" quat="0.707107 -0.707107 0 0">
                <joint name="j6" damping="0.3" armature="0.05"/>
                <inertial pos="0 0 0" mass="2.3466" diaginertia="0.00342213 0.00342213 0.00293325"/>
                <body name="link7" pos="0 0 0" quat="0.707107 0.707107 0 0">
                  <joint name="j7" damping="0.3" armature="0.05"/>
                  <inertial pos="0 0 0.106" mass="3.129" diaginertia="0.00572372 0.00572372 0.00316811"/>
                  <geom fromto="0 0 0 0 0 0.126" size="0.045"/>
                  <body name="tool" pos="0 0 0.126" quat="1 0 0 0">
                    <site name="ft" pos="0 0 0" size="0.01"/>
                    <geom fromto="0 0 0 0 0 0.05" size="0.02" rgba="0.9 0.5 0.1 1"/>
                    <site name="ee" pos="0 0 0.05" size="0.012" rgba="1 0 0 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="j1" ctrlrange="-176 176"/>
    <motor name="m2" joint="j2" ctrlrange="-176 176"/>
    <motor name="m3" joint="j3" ctrlrange="-110 110"/>
    <motor name="m4" joint="j4" ctrlrange="-110 110"/>
    <motor name="m5" joint="j5" ctrlrange="-110 110"/>
    <motor name="m6" joint="j6" ctrlrange="-40 40"/>
    <motor name="m7" joint="j7" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
