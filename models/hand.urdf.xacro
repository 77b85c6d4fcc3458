<?xml version="1.0"?>
<!--
  handpin hand model: a 27-DoF human hand and forearm, rooted at the fixed elbow.

    xacro hand.urdf.xacro hand_length:=0.19 side:=left > hand.urdf
    xacro hand.urdf.xacro shape:=my_hand.yaml > my_hand.urdf

  Arguments
    shape               a hand shape YAML file (handpin.HandShape.save, fit_shape,
                        calibrate_shape; docs/shape.md): the person's own MP / CM joint
                        positions and segment lengths, and the values of the arguments
                        below. A relative path is taken from the current directory ($PWD).
                        Default: none, the proportions below scaled to hand_length.
    hand_length    [m]  wrist crease to the tip of the middle finger (default 0.20,
                        the subject of Fujiki et al. 2004; with a shape: the file's, and
                        if given it must agree with the file)
    side                right | left; left is the true mirror image of right across
                        the palm's x-z plane (same joint names, limits and signs)
                        (default right; with a shape: the file's, and it must agree)
    forearm_length [m]  elbow centre to wrist centre; "auto" = 1.3 x hand_length
                        (default: auto, or the shape file's; given, it replaces the file's)
    marker_offset  [m]  skin surface to marker centre (marker radius for a ball on the
                        skin, default 0.005 or the shape file's; given, it replaces the file's)

  Frames (right hand; left: mirror)
    base           the model frame: origin at the elbow centre, which rests on the table.
                   At q = 0 the forearm and the flat, open hand lie along +x, back of the
                   hand up (+z), thumb toward +y.
    palm           origin at the wrist centre; x toward the middle finger's MP joint,
                   y toward the thumb side, z out of the back of the hand.
    <f>_tip        end of the distal phalanx (f = thumb, index, middle, ring, little).
    <m>_marker     centre of each marker: on the nail (fingers), on the dorsal wrist
                   (wrist_marker, carried by the forearm).

  Joints: the 27 of Fujiki et al. 2004, Table 1, limits in degrees exactly as printed.
    A negative pitch of a finger joint (MP, PIP, DIP; thumb MP, IP) flexes it toward the
    palm (-z of palm); a positive MP yaw moves a finger toward the thumb side.
    Thumb CM: yaw moves the metacarpal in the palm plane (negative: toward the index),
    pitch moves it out of the palm plane (positive: toward the palm side, palmar
    abduction, which is why Table 1 gives it -3..55), roll turns it about its own axis.
    Elbow: yaw swings the forearm on the table (negative: toward the thumb side),
    pitch lifts it (negative: hand up), roll turns it about its own axis (pronation /
    supination; negative: thumb side up, i.e. supination of a palm-down hand).
    Wrist: pitch is flexion (negative, toward the palm) / extension; yaw is radial
    (positive, toward the thumb) / ulnar deviation.

  Proportions (segment length / hand length), from Buchholz, Armstrong & Goldstein,
  "Anthropometric data for describing the kinematics of the human hand",
  Ergonomics 35(3):261-273, 1992 (Table 2, as commonly reproduced, e.g. in the
  hand-modelling literature that cites it):
    digit    metacarpal  proximal  middle  distal
    thumb      0.251      0.196      -     0.158
    index      0.463      0.245    0.143   0.097
    middle     0.446      0.266    0.170   0.108
    ring       0.421      0.244    0.165   0.107
    little     0.414      0.204    0.117   0.093
  MP joint centres (distal x hand length, radial x hand breadth), same source:
    index (0.447, 0.251), middle (0.446, 0), ring (0.409, -0.206), little (0.368, -0.402);
    thumb CM (0.073, 0.196); hand breadth = 0.45 x hand length.
  The middle finger then measures 0.446 + 0.266 + 0.170 + 0.108 = 0.990 hand lengths.
  Skin radii, the thumb's resting direction and the palm's thickness are rounded
  typical values (not from the source above); they shape the look and the inertia,
  not the kinematics the tracker relies on, except the marker heights above the bones.
  Inertia: every moving link has the mass of its skin primitives at the density of
  soft tissue (1060 kg/m^3), so physics engines accept the model. The fixed frames
  (tips, markers) and the root carry a negligible mass (1e-6 kg): a link without
  <inertial> is massless to Pinocchio and MuJoCo but 1 kg with unit inertia to PyBullet.
  With a shape file the bones, their skin and mass follow the file's lengths, the palm
  its knuckle line and the thenar pad the thumb's CM joint; the skin radii scale with
  hand_length.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="handpin_hand">

  <xacro:arg name="shape" default=""/>
  <xacro:arg name="hand_length" default=""/>
  <xacro:arg name="side" default=""/>
  <xacro:arg name="forearm_length" default=""/>
  <xacro:arg name="marker_offset" default=""/>

  <!-- the shape file, if any (S: its contents; xacro.load_yaml resolves a relative path
       against this file's folder, so it is made absolute against $PWD first) -->
  <xacro:property name="shape_arg" value="$(arg shape)"/>
  <xacro:property name="cwd" value="$(optenv PWD .)"/>
  <xacro:property name="use_shape" value="${shape_arg != ''}"/>
  <xacro:property name="S" value="${xacro.load_yaml(shape_arg if shape_arg.startswith('/') else cwd + '/' + shape_arg) if use_shape else None}"/>

  <xacro:property name="side_arg" value="$(arg side)"/>
  <xacro:property name="side" value="${side_arg if side_arg != '' else (str(S.side) if use_shape else 'right')}"/>
  <xacro:unless value="${side in ('right', 'left')}">
    ${xacro.fatal("side must be 'right' or 'left', got '" + side + "'")}
  </xacro:unless>
  <xacro:if value="${use_shape and side != S.side}">
    ${xacro.fatal("side:=" + side + " disagrees with the shape file's side " + str(S.side))}
  </xacro:if>
  <xacro:property name="hl_arg" value="$(arg hand_length)"/>
  <xacro:property name="L" value="${float(hl_arg) if hl_arg != '' else (float(S.hand_length) if use_shape else 0.20)}"/>
  <xacro:unless value="${L > 0}">
    ${xacro.fatal("hand_length must be a positive length in metres, got $(arg hand_length)")}
  </xacro:unless>
  <xacro:if value="${use_shape and max(L - S.hand_length, S.hand_length - L) > 1e-9}">
    ${xacro.fatal("hand_length:=$(arg hand_length) disagrees with the shape file's hand_length " + str(S.hand_length))}
  </xacro:if>
  <xacro:property name="fl_arg" value="$(arg forearm_length)"/>
  <xacro:property name="FL" value="${1.3 * L if fl_arg == 'auto' or (fl_arg == '' and not use_shape) else (float(fl_arg) if fl_arg != '' else float(S.forearm_length))}"/>
  <xacro:unless value="${FL > 0}">
    ${xacro.fatal("forearm_length must be 'auto' or a positive length in metres, got $(arg forearm_length)")}
  </xacro:unless>
  <xacro:property name="mo_arg" value="$(arg marker_offset)"/>
  <xacro:property name="MO" value="${float(mo_arg) if mo_arg != '' else (float(S.marker_offset) if use_shape else 0.005)}"/>
  <xacro:unless value="${MO >= 0}">
    ${xacro.fatal("marker_offset must be >= 0 metres, got $(arg marker_offset)")}
  </xacro:unless>

  <!-- s mirrors: y -> s*y; an axis (x, y, z) -> (s*x, y, s*z); rpy (r, p, y) -> (s*r, p, s*y) -->
  <xacro:property name="s" value="${1 if side == 'right' else -1}"/>
  <xacro:property name="B" value="${0.45 * L}"/>

  <!-- the shape: per digit the MP joint (thumb: CM joint) in the palm frame and the three
       segment lengths (fingers: proximal, middle, distal; thumb: metacarpal, proximal,
       distal). Default: the proportions above, base = (distal x L, s x radial x B, 0). -->
  <xacro:property name="D" value="${S.digits if use_shape else dict(
      thumb=dict(base=[0.073 * L, s * 0.196 * B, 0], lengths=[0.251 * L, 0.196 * L, 0.158 * L]),
      index=dict(base=[0.447 * L, s * 0.251 * B, 0], lengths=[0.245 * L, 0.143 * L, 0.097 * L]),
      middle=dict(base=[0.446 * L, s * 0.0 * B, 0], lengths=[0.266 * L, 0.170 * L, 0.108 * L]),
      ring=dict(base=[0.409 * L, s * -0.206 * B, 0], lengths=[0.244 * L, 0.165 * L, 0.107 * L]),
      little=dict(base=[0.368 * L, s * -0.402 * B, 0], lengths=[0.204 * L, 0.117 * L, 0.093 * L]))}"/>
  <xacro:property name="rho" value="1060.0"/>
  <xacro:property name="effort" value="5.0"/>
  <xacro:property name="velocity" value="10.0"/>

  <!-- skin radii [m] (rounded typical values, scaled with hand length) -->
  <xacro:property name="r_forearm_elbow" value="${0.19 * L}"/>
  <xacro:property name="r_forearm_wrist" value="${0.13 * L}"/>
  <xacro:property name="palm_thickness" value="${0.14 * L}"/>
  <xacro:property name="r_thumb" value="${0.05 * L}"/>
  <!-- thumb resting direction at q = 0: in the palm plane, this far toward the thumb
       side from the middle finger's axis; its MP and IP joints turned about the
       metacarpal so that they flex across the palm -->
  <xacro:property name="thumb_spread" value="${radians(35)}"/>
  <xacro:property name="thumb_pronation" value="${radians(-45)}"/>

  <material name="skin"><color rgba="0.88 0.70 0.58 1"/></material>

  <mujoco><compiler fusestatic="false" discardvisual="false"/></mujoco>

  <!-- ===== primitives: visual + collision (+ inertial) ===== -->

  <!-- cylinder along +x from x0 to x0 + length -->
  <xacro:macro name="skin_cylinder_x" params="x0 length radius y:=0 z:=0">
    <visual>
      <origin xyz="${x0 + length / 2} ${y} ${z}" rpy="0 ${pi / 2} 0"/>
      <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="${x0 + length / 2} ${y} ${z}" rpy="0 ${pi / 2} 0"/>
      <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
    </collision>
  </xacro:macro>

  <xacro:macro name="skin_sphere" params="radius x:=0 y:=0 z:=0">
    <visual>
      <origin xyz="${x} ${y} ${z}" rpy="0 0 0"/>
      <geometry><sphere radius="${radius}"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="${x} ${y} ${z}" rpy="0 0 0"/>
      <geometry><sphere radius="${radius}"/></geometry>
    </collision>
  </xacro:macro>

  <!-- inertia of a solid cylinder along +x starting at x0 -->
  <xacro:macro name="inertial_cylinder_x" params="x0 length radius">
    <xacro:property name="m" value="${rho * pi * radius ** 2 * length}"/>
    <inertial>
      <origin xyz="${x0 + length / 2} 0 0" rpy="0 0 0"/>
      <mass value="${m}"/>
      <inertia ixx="${m * radius ** 2 / 2}" ixy="0" ixz="0"
               iyy="${m * (3 * radius ** 2 + length ** 2) / 12}" iyz="0"
               izz="${m * (3 * radius ** 2 + length ** 2) / 12}"/>
    </inertial>
  </xacro:macro>

  <xacro:macro name="inertial_sphere" params="radius">
    <xacro:property name="m" value="${rho * 4 / 3 * pi * radius ** 3}"/>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="${m}"/>
      <inertia ixx="${2 * m * radius ** 2 / 5}" ixy="0" ixz="0"
               iyy="${2 * m * radius ** 2 / 5}" iyz="0" izz="${2 * m * radius ** 2 / 5}"/>
    </inertial>
  </xacro:macro>

  <!-- a small link holding a joint's second axis: a knuckle sphere -->
  <xacro:macro name="knuckle_link" params="name radius">
    <link name="${name}">
      <xacro:skin_sphere radius="${radius}"/>
      <xacro:inertial_sphere radius="${radius}"/>
    </link>
  </xacro:macro>

  <!-- a phalanx (or a metacarpal) along +x: a cylinder and a rounded far end -->
  <xacro:macro name="bone_link" params="name length radius end_radius">
    <link name="${name}">
      <xacro:skin_cylinder_x x0="0" length="${length - end_radius}" radius="${radius}"/>
      <xacro:skin_sphere radius="${end_radius}" x="${length - end_radius}"/>
      <xacro:inertial_cylinder_x x0="0" length="${length}" radius="${radius}"/>
    </link>
  </xacro:macro>

  <xacro:macro name="revolute" params="name parent child xyz axis lower upper rpy:='0 0 0'">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <axis xyz="${axis}"/>
      <limit lower="${radians(lower)}" upper="${radians(upper)}" effort="${effort}" velocity="${velocity}"/>
    </joint>
  </xacro:macro>

  <!-- a negligible mass (a 1.6 mm bead of tissue) for links that only mark a frame: without
       <inertial> PyBullet would give them 1 kg, Pinocchio and MuJoCo nothing -->
  <xacro:macro name="negligible_inertial">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1e-06"/>
      <inertia ixx="1e-12" ixy="0" ixz="0" iyy="1e-12" iyz="0" izz="1e-12"/>
    </inertial>
  </xacro:macro>

  <xacro:macro name="fixed_frame" params="name parent xyz">
    <joint name="${name}_joint" type="fixed">
      <parent link="${parent}"/>
      <child link="${name}"/>
      <origin xyz="${xyz}" rpy="0 0 0"/>
    </joint>
    <link name="${name}">
      <xacro:negligible_inertial/>
    </link>
  </xacro:macro>

  <!-- ===== elbow and forearm ===== -->

  <link name="base">
    <xacro:skin_sphere radius="${r_forearm_elbow}"/>
    <xacro:negligible_inertial/>
  </link>
  <xacro:revolute name="elbow_yaw" parent="base" child="elbow_link_1"
                  xyz="0 0 0" axis="0 0 ${-s}" lower="-100" upper="60"/>
  <xacro:knuckle_link name="elbow_link_1" radius="${0.9 * r_forearm_elbow}"/>
  <xacro:revolute name="elbow_pitch" parent="elbow_link_1" child="elbow_link_2"
                  xyz="0 0 0" axis="0 1 0" lower="-50" upper="5"/>
  <xacro:knuckle_link name="elbow_link_2" radius="${0.8 * r_forearm_elbow}"/>
  <xacro:revolute name="elbow_roll" parent="elbow_link_2" child="forearm"
                  xyz="0 0 0" axis="${-s} 0 0" lower="-60" upper="10"/>
  <link name="forearm">
    <xacro:skin_cylinder_x x0="0" length="${FL / 2}" radius="${r_forearm_elbow}"/>
    <xacro:skin_cylinder_x x0="${FL / 2}" length="${FL / 2}" radius="${r_forearm_wrist}"/>
    <xacro:inertial_cylinder_x x0="0" length="${FL}" radius="${(r_forearm_elbow + r_forearm_wrist) / 2}"/>
  </link>
  <!-- dorsal wrist marker: on the back of the distal forearm, just proximal to the wrist -->
  <xacro:fixed_frame name="wrist_marker" parent="forearm"
                     xyz="${FL - 0.05 * L} 0 ${r_forearm_wrist + MO}"/>

  <!-- ===== wrist and palm ===== -->

  <xacro:revolute name="wrist_pitch" parent="forearm" child="wrist_link"
                  xyz="${FL} 0 0" axis="0 -1 0" lower="-90" upper="50"/>
  <xacro:knuckle_link name="wrist_link" radius="${0.9 * r_forearm_wrist}"/>
  <xacro:revolute name="wrist_yaw" parent="wrist_link" child="palm"
                  xyz="0 0 0" axis="0 0 ${s}" lower="-30" upper="30"/>

  <!-- palm: a slab from the wrist to the knuckles, a roll across the knuckles and the
       thenar eminence toward the thumb; its sides follow the index and little MP joints,
       its length the middle one's, the thenar pad the thumb's CM joint -->
  <xacro:property name="palm_y_thumb" value="${s * D['index']['base'][1] + 0.05 * L}"/>
  <xacro:property name="palm_y_little" value="${s * D['little']['base'][1] - 0.045 * L}"/>
  <xacro:property name="palm_len" value="${0.40 * L * (D['middle']['base'][0] / (0.446 * L))}"/>
  <xacro:property name="thenar_x" value="${0.16 * L + (D['thumb']['base'][0] - 0.073 * L)}"/>
  <xacro:property name="thenar_y" value="${s * 0.17 * B + (D['thumb']['base'][1] - s * 0.196 * B)}"/>
  <link name="palm">
    <visual>
      <origin xyz="${palm_len / 2} ${s * (palm_y_thumb + palm_y_little) / 2} 0" rpy="0 0 0"/>
      <geometry><box size="${palm_len} ${palm_y_thumb - palm_y_little} ${palm_thickness}"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="${palm_len / 2} ${s * (palm_y_thumb + palm_y_little) / 2} 0" rpy="0 0 0"/>
      <geometry><box size="${palm_len} ${palm_y_thumb - palm_y_little} ${palm_thickness}"/></geometry>
    </collision>
    <visual>
      <origin xyz="${palm_len} ${s * (palm_y_thumb + palm_y_little) / 2} 0" rpy="${pi / 2} 0 0"/>
      <geometry><cylinder radius="${palm_thickness / 2}" length="${palm_y_thumb - palm_y_little}"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="${palm_len} ${s * (palm_y_thumb + palm_y_little) / 2} 0" rpy="${pi / 2} 0 0"/>
      <geometry><cylinder radius="${palm_thickness / 2}" length="${palm_y_thumb - palm_y_little}"/></geometry>
    </collision>
    <visual>
      <origin xyz="${thenar_x} ${thenar_y} ${-0.02 * L}" rpy="0 ${pi / 2} ${s * radians(20)}"/>
      <geometry><cylinder radius="${0.07 * L}" length="${0.22 * L}"/></geometry>
      <material name="skin"/>
    </visual>
    <collision>
      <origin xyz="${thenar_x} ${thenar_y} ${-0.02 * L}" rpy="0 ${pi / 2} ${s * radians(20)}"/>
      <geometry><cylinder radius="${0.07 * L}" length="${0.22 * L}"/></geometry>
    </collision>
    <xacro:property name="m_palm" value="${rho * palm_len * (palm_y_thumb - palm_y_little) * palm_thickness}"/>
    <inertial>
      <origin xyz="${palm_len / 2} ${s * (palm_y_thumb + palm_y_little) / 2} 0" rpy="0 0 0"/>
      <mass value="${m_palm}"/>
      <inertia ixx="${m_palm * ((palm_y_thumb - palm_y_little) ** 2 + palm_thickness ** 2) / 12}" ixy="0" ixz="0"
               iyy="${m_palm * (palm_len ** 2 + palm_thickness ** 2) / 12}" iyz="0"
               izz="${m_palm * (palm_len ** 2 + (palm_y_thumb - palm_y_little) ** 2) / 12}"/>
    </inertial>
  </link>

  <!-- ===== thumb: CM yaw, pitch, roll; MP yaw, pitch; IP ===== -->

  <xacro:property name="t1" value="${D['thumb']['lengths'][0]}"/>
  <xacro:property name="t2" value="${D['thumb']['lengths'][1]}"/>
  <xacro:property name="t3" value="${D['thumb']['lengths'][2]}"/>
  <xacro:property name="tb" value="${D['thumb']['base']}"/>
  <xacro:revolute name="thumb_cm_yaw" parent="palm" child="thumb_cm_link_1"
                  xyz="${tb[0]} ${tb[1]} ${tb[2]}" rpy="0 0 ${s * thumb_spread}"
                  axis="0 0 ${s}" lower="-32" upper="5"/>
  <xacro:knuckle_link name="thumb_cm_link_1" radius="${1.1 * r_thumb}"/>
  <xacro:revolute name="thumb_cm_pitch" parent="thumb_cm_link_1" child="thumb_cm_link_2"
                  xyz="0 0 0" axis="0 1 0" lower="-3" upper="55"/>
  <xacro:knuckle_link name="thumb_cm_link_2" radius="${1.05 * r_thumb}"/>
  <xacro:revolute name="thumb_cm_roll" parent="thumb_cm_link_2" child="thumb_metacarpal"
                  xyz="0 0 0" axis="${s} 0 0" lower="-60" upper="60"/>
  <xacro:bone_link name="thumb_metacarpal" length="${t1}" radius="${1.1 * r_thumb}" end_radius="${r_thumb}"/>
  <xacro:revolute name="thumb_mp_yaw" parent="thumb_metacarpal" child="thumb_mp_link"
                  xyz="${t1} 0 0" rpy="${s * thumb_pronation} 0 0"
                  axis="0 0 ${s}" lower="-60" upper="20"/>
  <xacro:knuckle_link name="thumb_mp_link" radius="${r_thumb}"/>
  <xacro:revolute name="thumb_mp_pitch" parent="thumb_mp_link" child="thumb_proximal"
                  xyz="0 0 0" axis="0 -1 0" lower="-60" upper="5"/>
  <xacro:bone_link name="thumb_proximal" length="${t2}" radius="${r_thumb}" end_radius="${0.95 * r_thumb}"/>
  <xacro:revolute name="thumb_ip" parent="thumb_proximal" child="thumb_distal"
                  xyz="${t2} 0 0" axis="0 -1 0" lower="-80" upper="0"/>
  <xacro:bone_link name="thumb_distal" length="${t3}" radius="${0.95 * r_thumb}" end_radius="${0.9 * r_thumb}"/>
  <xacro:fixed_frame name="thumb_tip" parent="thumb_distal" xyz="${t3} 0 0"/>
  <xacro:fixed_frame name="thumb_marker" parent="thumb_distal"
                     xyz="${0.6 * t3} 0 ${0.95 * r_thumb + MO}"/>

  <!-- ===== fingers: MP yaw, MP pitch, PIP, DIP ===== -->

  <xacro:macro name="finger" params="name radius">
    <xacro:property name="base" value="${D[name]['base']}"/>
    <xacro:property name="l1" value="${D[name]['lengths'][0]}"/>
    <xacro:property name="l2" value="${D[name]['lengths'][1]}"/>
    <xacro:property name="l3" value="${D[name]['lengths'][2]}"/>
    <xacro:revolute name="${name}_mp_yaw" parent="palm" child="${name}_knuckle"
                    xyz="${base[0]} ${base[1]} ${base[2]}" axis="0 0 ${s}" lower="-25" upper="25"/>
    <xacro:knuckle_link name="${name}_knuckle" radius="${1.05 * radius}"/>
    <xacro:revolute name="${name}_mp_pitch" parent="${name}_knuckle" child="${name}_proximal"
                    xyz="0 0 0" axis="0 -1 0" lower="-90" upper="45"/>
    <xacro:bone_link name="${name}_proximal" length="${l1}" radius="${radius}" end_radius="${0.95 * radius}"/>
    <xacro:revolute name="${name}_pip" parent="${name}_proximal" child="${name}_middle"
                    xyz="${l1} 0 0" axis="0 -1 0" lower="-100" upper="0"/>
    <xacro:bone_link name="${name}_middle" length="${l2}" radius="${0.92 * radius}" end_radius="${0.88 * radius}"/>
    <xacro:revolute name="${name}_dip" parent="${name}_middle" child="${name}_distal"
                    xyz="${l2} 0 0" axis="0 -1 0" lower="-80" upper="0"/>
    <xacro:bone_link name="${name}_distal" length="${l3}" radius="${0.85 * radius}" end_radius="${0.8 * radius}"/>
    <xacro:fixed_frame name="${name}_tip" parent="${name}_distal" xyz="${l3} 0 0"/>
    <!-- on the nail: over the distal half of the distal phalanx -->
    <xacro:fixed_frame name="${name}_marker" parent="${name}_distal"
                       xyz="${0.6 * l3} 0 ${0.85 * radius + MO}"/>
  </xacro:macro>

  <xacro:finger name="index" radius="${0.047 * L}"/>
  <xacro:finger name="middle" radius="${0.048 * L}"/>
  <xacro:finger name="ring" radius="${0.045 * L}"/>
  <xacro:finger name="little" radius="${0.040 * L}"/>

</robot>
