<!-- Right hand wearing the SGPN soft pneumatic glove (five PNBA actuators), for MuJoCo MJX.
     Segment lengths of an adult hand of length 0.19 m (index 47/27/20 mm, thumb 46/34/28 mm), close to
     the proportions of Buchholz et al. 1992; timestep 5 ms = 10 substeps per 20 Hz sample.
     Palm frame (= world frame, the palm is welded): x radial (towards the thumb), y distal (towards the fingertips), z palmar (out of the palm). Every hinge flexes about its body +x axis,
     so positive angles are flexion. No joint limits, no contacts, no actuators: the model has no constraint
     rows, so reverse-mode autodiff works through mjx.step. Pressure torques, actuator elastomer stiffness,
     the wearer's passive stiffness and smooth end-range stops are applied from JAX (qfrc_applied) and damping
     through dof_damping (integrated implicitly by the Euler integrator); see jaxglove/plant/pneumatic.py.
     Masses are finger segment plus the glove/actuator share on it (kg). Sites are the Leap Motion joint points. -->
<mujoco model="hand_pneumatic">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="0.005" integrator="Euler" gravity="0 0 9.81">
    <flag contact="disable" constraint="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="1 0 0" limited="false" damping="0.005" armature="0"/>  <!-- damping: C-MuJoCo viewing only; MJX uses PneumaticParams -->
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.85 0.7 0.6 1"/>
    <site size="0.003" rgba="0.1 0.3 0.9 1"/>
  </default>
  <worldbody>
    <body name="palm" pos="0 0 0">
      <geom name="palm" type="box" size="0.042 0.045 0.012" pos="0 0.0 0" mass="0.35" rgba="0.8 0.65 0.55 1"/>
      <site name="palm_centre" pos="0 0 0"/>
      <site name="index_metacarpal_base" pos="0.015 -0.03 0"/>
      <site name="middle_metacarpal_base" pos="0.005 -0.025 0"/>
      <site name="ring_metacarpal_base" pos="-0.006 -0.022 0"/>
      <site name="pinky_metacarpal_base" pos="-0.017 -0.022 0"/>
      <body name="thumb_proximal" pos="0.021 -0.03 0.012" quat="0.873242 0.135199 -0.297199 -0.361722">  <!-- anatomical 1st metacarpal = Leap thumb proximal bone; Leap's thumb metacarpal has zero length, its base is thumb_proximal_base -->
        <joint name="thumb_cmc"/>
        <site name="thumb_proximal_base" pos="0 0 0"/>
        <geom name="thumb_proximal" fromto="0 0 0 0 0.046 0" size="0.011" mass="0.03"/>
        <body name="thumb_intermediate" pos="0 0.046 0">
          <joint name="thumb_mcp"/>
          <site name="thumb_intermediate_base" pos="0 0 0"/>
          <geom name="thumb_intermediate" fromto="0 0 0 0 0.034 0" size="0.0095" mass="0.014"/>
          <body name="thumb_distal" pos="0 0.034 0">
            <joint name="thumb_ip"/>
            <site name="thumb_distal_base" pos="0 0 0"/>
            <geom name="thumb_distal" fromto="0 0 0 0 0.028 0" size="0.0085" mass="0.009"/>
            <site name="thumb_tip" pos="0 0.028 0"/>
          </body>
        </body>
      </body>
      <body name="index_proximal" pos="0.026 0.04 0" quat="0.998988 0 0 -0.0449848">
        <joint name="index_mcp"/>
        <site name="index_proximal_base" pos="0 0 0"/>
        <geom name="index_proximal" fromto="0 0 0 0 0.047 0" size="0.009" mass="0.014"/>
        <body name="index_intermediate" pos="0 0.047 0">
          <joint name="index_pip"/>
          <site name="index_intermediate_base" pos="0 0 0"/>
          <geom name="index_intermediate" fromto="0 0 0 0 0.027 0" size="0.008" mass="0.008"/>
          <body name="index_distal" pos="0 0.027 0">
            <joint name="index_dip"/>
            <site name="index_distal_base" pos="0 0 0"/>
            <geom name="index_distal" fromto="0 0 0 0 0.02 0" size="0.007" mass="0.006"/>
            <site name="index_tip" pos="0 0.02 0"/>
          </body>
        </body>
      </body>
      <body name="middle_proximal" pos="0.007 0.043 0" quat="1 0 0 0">
        <joint name="middle_mcp"/>
        <site name="middle_proximal_base" pos="0 0 0"/>
        <geom name="middle_proximal" fromto="0 0 0 0 0.051 0" size="0.0092" mass="0.016"/>
        <body name="middle_intermediate" pos="0 0.051 0">
          <joint name="middle_pip"/>
          <site name="middle_intermediate_base" pos="0 0 0"/>
          <geom name="middle_intermediate" fromto="0 0 0 0 0.032 0" size="0.0082" mass="0.009"/>
          <body name="middle_distal" pos="0 0.032 0">
            <joint name="middle_dip"/>
            <site name="middle_distal_base" pos="0 0 0"/>
            <geom name="middle_distal" fromto="0 0 0 0 0.022 0" size="0.0072" mass="0.006"/>
            <site name="middle_tip" pos="0 0.022 0"/>
          </body>
        </body>
      </body>
      <body name="ring_proximal" pos="-0.011 0.04 0" quat="0.998988 0 0 0.0449848">
        <joint name="ring_mcp"/>
        <site name="ring_proximal_base" pos="0 0 0"/>
        <geom name="ring_proximal" fromto="0 0 0 0 0.047 0" size="0.0085" mass="0.013"/>
        <body name="ring_intermediate" pos="0 0.047 0">
          <joint name="ring_pip"/>
          <site name="ring_intermediate_base" pos="0 0 0"/>
          <geom name="ring_intermediate" fromto="0 0 0 0 0.031 0" size="0.0077" mass="0.008"/>
          <body name="ring_distal" pos="0 0.031 0">
            <joint name="ring_dip"/>
            <site name="ring_distal_base" pos="0 0 0"/>
            <geom name="ring_distal" fromto="0 0 0 0 0.021 0" size="0.0068" mass="0.005"/>
            <site name="ring_tip" pos="0 0.021 0"/>
          </body>
        </body>
      </body>
      <body name="pinky_proximal" pos="-0.028 0.033 0" quat="0.995004 0 0 0.0998334">
        <joint name="pinky_mcp"/>
        <site name="pinky_proximal_base" pos="0 0 0"/>
        <geom name="pinky_proximal" fromto="0 0 0 0 0.037 0" size="0.0075" mass="0.009"/>
        <body name="pinky_intermediate" pos="0 0.037 0">
          <joint name="pinky_pip"/>
          <site name="pinky_intermediate_base" pos="0 0 0"/>
          <geom name="pinky_intermediate" fromto="0 0 0 0 0.022 0" size="0.0068" mass="0.005"/>
          <body name="pinky_distal" pos="0 0.022 0">
            <joint name="pinky_dip"/>
            <site name="pinky_distal_base" pos="0 0 0"/>
            <geom name="pinky_distal" fromto="0 0 0 0 0.019 0" size="0.006" mass="0.004"/>
            <site name="pinky_tip" pos="0 0.019 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
