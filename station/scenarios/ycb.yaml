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
