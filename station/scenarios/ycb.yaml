# The YCB objects of Drake's drake_models package (station.sim.object_sets) seen by a
# 1280x960 camera (same pose and field of view as the default 640x480 one): real printed
# artwork is sparse, and at 640x480 a YCB object gives 40-95 SIFT features. Build its
# templates with this scenario: occgrasp templates build --scenario station/scenarios/ycb.yaml
#   --out templates_ycb
object_set: ycb
camera:
  width: 1280
  height: 960
