<mujoco model="ur5">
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
      <joint name="j1" damping="2" armature="0.2"/>
      <inertial pos="0 -0.00193 0.063549" mass="3.7" diaginertia="0.00777 0.00777 0.00666"/>
      <geom fromto="0 0 0 0 0 0.089159" size="0.06"/>
      <body name="link2" pos="0 0 0.089159" quat="0.707107 0.707107 0 0">
        <joint name="j2" damping="2" armature="0.2"/>
        <inertial pos="-0.2125 0 0.11336" mass="8.393" diaginertia="0.012237 0.132451 0.132451"/>
        <geom fromto="0 0 0 -0.425 0 0" size="0.054"/>
        <body name="link3" pos="-0.425 0 0" quat="1 0 0 0">
          <joint name="j3" damping="1.5" armature="0.1"/>
          <inertial pos="-0.24225 0 0.0265" mass="2.275" diaginertia="0.00230344 0.030321 0.030321"/>
          <geom fromto="0 0 0 -0.39225 0 0" size="0.045"/>
          <body name="link4" pos="-0.39225 0 0" quat="1 0 0 0">
            <joint name="j4" damping="0.5" armature="0.03"/>
            <inertial pos="0 -0.01634 0.10735" mass="1.219" diaginertia="0.00169784 0.00169784 0.0009752"/>
            <geom fromto="0 0 0 0 0 0.10915" size="0.04"/>
            <body name="link5" pos="0 0 0.10915" quat="0.707107 0.707107 0 0">
              <joint name="j5" damping="0.5" armature="0.03"/>
              <inertial pos="0 0.01634 0.09285" mass="1.219" diaginertia="0.00139765 0.00139765 0.0009752"/>
              <geom fromto="0 0 0 0 0 0.09465" size="0.04"/>
              <body name="link6" pos="0 0 0.09465" quat="0.707107 -0.707107 0 0">
                <joint name="j6" damping="0.5" armature="0.03"/>
                <inertial pos="0 0 0.081141" mass="0.1879" diaginertia="0.000163603 0.000163603 0.000115089"/>
                <geom fromto="0 0 0 0 0 0.0823" size="0.035"/>
                <body name="tool" pos="0 0 0.0823" quat="1 0 0 0">
                  <site name="ft" pos="0 0 0" size="0.01"/>
                  <geom fromto="0 0 0 0 0 0.1" size="0.02" rgba="0.9 0.5 0.1 1"/>
                  <site name="ee" pos="0 0 0.1" size="0.012" rgba="1 0 0 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="j1" ctrlrange="-150 150"/>
    <motor name="m2" joint="j2" ctrlrange="-150 150"/>
    <motor name="m3" joint="j3" ctrlrange="-150 150"/>
    <motor name="m4" joint="j4" ctrlrange="-28 28"/>
    <motor name="m5" joint="j5" ctrlrange="-28 28"/>
    <motor name="m6" joint="j6" ctrlrange="-28 28"/>
  </actuator>
</mujoco>
