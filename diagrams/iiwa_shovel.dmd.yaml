# The digging scene's fixed models (Rey Sec. 6): KUKA LBR iiwa 14 on the world
# origin, the shovel welded to its flange, the gravel box in front of the robot.
# Pebbles, the ground and the plant/contact settings are added by the scenario.
#
# Paths use package://dsrl_drake/..., the package "dsrl_drake" being the
# repository root; register it with dsrl_drake.models.add_package_paths(parser)
# (dsrl_drake.models.load_iiwa_shovel does it).
#
# Task plane: world x-z (y = 0). x1 = world x (forward, horizontal), x2 = world z
# (up), phi = pitch of the shovel in that plane (counter-clockwise seen from -y,
# i.e. a rotation about -y; phi > 0 lifts the blade tip).
#
# Shovel weld (the 6-axis F/T sensor of the paper, a WeldJoint whose reaction force
# is MultibodyPlant's reaction-forces output): X_FS, F = iiwa::iiwa_flange, S =
# shovel::shovel, is a rotation of pi about the flange's y axis (rpy 0 180 0 deg),
# no offset. So the handle runs along the flange's +z (out of the flange) and the
# blade points along -x_F; with the arm in the plane (q1 = q3 = q5 = q7 = 0) and
# the flange pointing down, the blade is level and points along +x: the tool frame
# shovel::shovel_tcp is then aligned with the world (phi = 0).
#
# default_joint_positions = dsrl_drake.models.NOMINAL_Q (a test checks they agree):
# the shovel TCP is about (0.60, 0, 0.15) m, blade level, over the box.
#
# Gravel box: inner 0.50 (x) x 0.30 (y) x 0.20 (height) m, inner floor centre at
# world (0.65, 0, 0): x in [0.40, 0.90], y in [-0.15, 0.15], z in [0, 0.20].
directives:
- add_model:
    name: iiwa
    file: package://dsrl_drake/models/iiwa14_primitive.sdf
    default_joint_positions:
      iiwa_joint_1: [0.0]
      iiwa_joint_2: [0.39]
      iiwa_joint_3: [0.0]
      iiwa_joint_4: [-1.63]
      iiwa_joint_5: [0.0]
      iiwa_joint_6: [1.12]
      iiwa_joint_7: [0.0]
- add_weld:
    parent: world
    child: iiwa::iiwa_link_0
- add_model:
    name: shovel
    file: package://dsrl_drake/models/shovel.sdf
- add_weld:
    parent: iiwa::iiwa_flange
    child: shovel::shovel
    X_PC:
      translation: [0.0, 0.0, 0.0]
      rotation: !Rpy { deg: [0.0, 180.0, 0.0] }
- add_model:
    name: gravel_box
    file: package://dsrl_drake/models/gravel_box.sdf
- add_weld:
    parent: world
    child: gravel_box::gravel_box
    X_PC:
      translation: [0.65, 0.0, 0.0]
# The arm and the shovel never collide with each other (the shovel is rigidly
# held; the arm's own self-filter is in its SDF).
- add_collision_filter_group:
    name: robot_and_tool
    members:
    - iiwa::iiwa_link_0
    - iiwa::iiwa_link_1
    - iiwa::iiwa_link_2
    - iiwa::iiwa_link_3
    - iiwa::iiwa_link_4
    - iiwa::iiwa_link_5
    - iiwa::iiwa_link_6
    - iiwa::iiwa_link_7
    - shovel::shovel
    ignored_collision_filter_groups: [robot_and_tool]
