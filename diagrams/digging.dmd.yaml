# The digging scene's fixed models (Rey Sec. 6): the iiwa 14 with the shovel
# welded to its flange (the weld is the F/T sensor) and the gravel box, from
# iiwa_shovel.dmd.yaml. The pebbles are added by dsrl_drake.scenarios.digging from
# the scenario config (diagrams/digging_scenario.yaml, section "gravel": count,
# radius, mass, friction, planar or free joints), since their number and size are
# scenario parameters.
#
# Task plane: world x-z (y = 0); x1 = world x, x2 = world z, phi = pitch about
# world -y. Gravel box inner volume x in [0.40, 0.90], y in [-0.15, 0.15],
# z in [0, 0.20] (world).
directives:
- add_directives:
    file: package://dsrl_drake/diagrams/iiwa_shovel.dmd.yaml
