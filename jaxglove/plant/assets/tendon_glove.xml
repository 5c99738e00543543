<!--
  Tendon-driven soft glove on a human hand (index and middle fingers, thumb support), for MuJoCo / MJX.

  Frame: x distal (along the extended fingers), y lateral (index at +y), z dorsal (back of the hand);
  the palm faces -z. All hinge axes are +y, so a positive joint angle is flexion (fingertip toward -z).
  Units: SI (m, kg, s).

  Physics that is deliberately NOT in this file (it is computed in JAX, jaxglove/plant/glove.py, and
  applied through qfrc_applied / xfrc_applied / actuator ctrl):
    * contacts: disabled (flag contact="disable"); the object is a Kelvin-Voigt penalty at the fingertips;
    * joint limits: none; soft end-range torques (double exponential) are applied as qfrc_applied;
    * the wearer's passive stiffness; joint damping is dof_damping (set per rollout from GloveParams);
    * tendon tension: the tendon-sheath layer computes the distal tension T_d and drives the four
      tendon actuators with ctrl = -T_d (gain 1, so the actuator pulls the tendon with T_d newtons).
  Hence the model has no constraint rows: MJX steps it without a solver while_loop, and reverse-mode
  differentiation works.
-->
<mujoco model="jaxglove_tendon_glove">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="Euler" gravity="0 0 0">
    <flag contact="disable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 1 0" armature="2e-5" damping="0.01"/>
    <geom type="capsule" contype="0" conaffinity="0" density="1100" rgba="0.85 0.7 0.6 1"/>
    <site size="0.002" rgba="0.2 0.2 0.9 1"/>
    <general gainprm="1" ctrllimited="false"/>
  </default>

  <worldbody>
    <body name="palm" pos="0 0 0">
      <geom name="palm" type="box" pos="-0.045 0 0" size="0.045 0.022 0.011" rgba="0.6 0.6 0.65 1"/>
      <!-- thumb guard: the thumb held in opposition, supporting the object from the palm side -->
      <geom name="thumb_support" type="capsule" fromto="-0.06 0.03 -0.02 -0.036 0.0 -0.055" size="0.011"
            rgba="0.5 0.5 0.7 1"/>
      <!-- the object span (thumb to fingertip contact) is measured from this site along +x -->
      <site name="thumb_tip" pos="-0.03 0.0 -0.057"/>
      <!-- sheath exits (tendon origins) at the wrist: palmar for flexion, dorsal for extension -->
      <site name="flex_sheath_index" pos="-0.09 0.01 -0.012"/>
      <site name="flex_sheath_middle" pos="-0.09 -0.01 -0.012"/>
      <site name="ext_sheath_index" pos="-0.09 0.01 0.012"/>
      <site name="ext_sheath_middle" pos="-0.09 -0.01 0.012"/>
      <site name="flex_palm_index" pos="-0.012 0.01 -0.013"/>
      <site name="flex_palm_middle" pos="-0.012 -0.01 -0.013"/>
      <site name="ext_palm_index" pos="-0.012 0.01 0.013"/>
      <site name="ext_palm_middle" pos="-0.012 -0.01 0.013"/>

      <body name="index_proximal" pos="0 0.01 0">
        <joint name="index_mcp"/>
        <geom fromto="0 0 0 0.045 0 0" size="0.0095"/>
        <site name="index_flex_p1" pos="0.010 0 -0.013"/>
        <site name="index_flex_p2" pos="0.036 0 -0.012"/>
        <site name="index_ext_p1" pos="0.010 0 0.012"/>
        <site name="index_ext_p2" pos="0.036 0 0.011"/>
        <body name="index_middle" pos="0.045 0 0">
          <joint name="index_pip"/>
          <geom fromto="0 0 0 0.026 0 0" size="0.0085"/>
          <site name="index_flex_m1" pos="0.007 0 -0.011"/>
          <site name="index_flex_m2" pos="0.020 0 -0.010"/>
          <site name="index_ext_m1" pos="0.007 0 0.010"/>
          <site name="index_ext_m2" pos="0.020 0 0.009"/>
          <body name="index_distal" pos="0.026 0 0">
            <joint name="index_dip"/>
            <geom fromto="0 0 0 0.017 0 0" size="0.008"/>
            <site name="index_flex_d1" pos="0.008 0 -0.009"/>
            <site name="index_ext_d1" pos="0.008 0 0.009"/>
            <!-- fingertip pad (FSR location): the contact point of the Kelvin-Voigt object -->
            <site name="index_tip" pos="0.016 0 -0.006"/>
          </body>
        </body>
      </body>

      <body name="middle_proximal" pos="0 -0.01 0">
        <joint name="middle_mcp"/>
        <geom fromto="0 0 0 0.048 0 0" size="0.0095"/>
        <site name="middle_flex_p1" pos="0.010 0 -0.013"/>
        <site name="middle_flex_p2" pos="0.039 0 -0.012"/>
        <site name="middle_ext_p1" pos="0.010 0 0.012"/>
        <site name="middle_ext_p2" pos="0.039 0 0.011"/>
        <body name="middle_middle" pos="0.048 0 0">
          <joint name="middle_pip"/>
          <geom fromto="0 0 0 0.029 0 0" size="0.0085"/>
          <site name="middle_flex_m1" pos="0.007 0 -0.011"/>
          <site name="middle_flex_m2" pos="0.022 0 -0.010"/>
          <site name="middle_ext_m1" pos="0.007 0 0.010"/>
          <site name="middle_ext_m2" pos="0.022 0 0.009"/>
          <body name="middle_distal" pos="0.029 0 0">
            <joint name="middle_dip"/>
            <geom fromto="0 0 0 0.018 0 0" size="0.008"/>
            <site name="middle_flex_d1" pos="0.008 0 -0.009"/>
            <site name="middle_ext_d1" pos="0.008 0 0.009"/>
            <site name="middle_tip" pos="0.017 0 -0.006"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <spatial name="flex_index" width="0.001" rgba="0.9 0.2 0.2 1">
      <site site="flex_sheath_index"/> <site site="flex_palm_index"/>
      <site site="index_flex_p1"/> <site site="index_flex_p2"/>
      <site site="index_flex_m1"/> <site site="index_flex_m2"/> <site site="index_flex_d1"/>
    </spatial>
    <spatial name="flex_middle" width="0.001" rgba="0.9 0.2 0.2 1">
      <site site="flex_sheath_middle"/> <site site="flex_palm_middle"/>
      <site site="middle_flex_p1"/> <site site="middle_flex_p2"/>
      <site site="middle_flex_m1"/> <site site="middle_flex_m2"/> <site site="middle_flex_d1"/>
    </spatial>
    <spatial name="ext_index" width="0.001" rgba="0.2 0.2 0.9 1">
      <site site="ext_sheath_index"/> <site site="ext_palm_index"/>
      <site site="index_ext_p1"/> <site site="index_ext_p2"/>
      <site site="index_ext_m1"/> <site site="index_ext_m2"/> <site site="index_ext_d1"/>
    </spatial>
    <spatial name="ext_middle" width="0.001" rgba="0.2 0.2 0.9 1">
      <site site="ext_sheath_middle"/> <site site="ext_palm_middle"/>
      <site site="middle_ext_p1"/> <site site="middle_ext_p2"/>
      <site site="middle_ext_m1"/> <site site="middle_ext_m2"/> <site site="middle_ext_d1"/>
    </spatial>
  </tendon>

  <actuator>
    <!-- ctrl = -T_d (N): a negative tendon force shortens (pulls) the tendon -->
    <general name="flex_index" tendon="flex_index"/>
    <general name="flex_middle" tendon="flex_middle"/>
    <general name="ext_index" tendon="ext_index"/>
    <general name="ext_middle" tendon="ext_middle"/>
  </actuator>
</mujoco>
