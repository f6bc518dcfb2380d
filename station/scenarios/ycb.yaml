# The YCB objects of Drake's drake_models package (station.sim.object_sets) seen by a
# 1280x960 camera (same pose and field of view as the default 640x480 one): real printed
# artwork is sparse, and at 640x480 a YCB object gives 40-95 SIFT features. Build its
# templates with this scenario: occgrasp templates build --scenario station/scenarios/ycb.yaml
#   --out templates_ycb
object_set: ycb
camera:
  width: 1280
  height: 960
# The YCB boxes are heavy (the sugar box 0.514 kg): commanded shut, the WSG presses with
# kp x opening (about 8 N on the sugar box's 39 mm side) and they slide out as they are
# lifted. Where the camera sees nothing lying on the target (and always when clearing the
# table), the fingers are commanded past shut to press with the 80 N force limit.
gripper_firm_force: 80.0
# A target something lies on is gripped weakly (above), and held 0.2 m off its centre's aim
# (at most the grasp's 30 mm slide) away from what lies on it: it pivots in the pads and the
# gelatin box lying on a sugar box slides off, where through the centre it was carried into
# the bin. Chosen on dev seeds (YCB single target 0.75 -> 0.825); the bundled default keeps 0
# (its single target 0.97 -> 0.95: a tea box lifted the spatula lying on it).
cover_shed_offset: 0.2
