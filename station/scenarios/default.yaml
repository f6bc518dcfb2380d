# occgrasp default scenario (loaded with pydrake.common.yaml.yaml_load_typed into
# station.sim.scenario.Scenario; every field not given here keeps its dataclass default).
robot: bundled            # or drake_models: the real iiwa14 + WSG 50 (needs internet)
seed: 7
plant_config:
  time_step: 0.005
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: lagged
camera:
  name: overhead
  width: 640
  height: 480
  focal: !FovDegrees
    y: 40.0
  clipping_near: 0.05
  clipping_far: 3.0
  z_near: 0.05
  z_far: 3.0
  X_PB:
    translation: [0.6, 0.0, 0.8]
    rotation: !Rpy
      deg: [180.0, 0.0, -90.0]
  renderer_name: vtk
  background:
    rgba: [0.35, 0.38, 0.42, 1.0]
  rgb: true
  depth: true
  label: true
scene:
  # Scene family (station.scenes): lean (one occluder on one end, the original scenes),
  # pile (4-8 objects dropped over the target) or packed (side by side, touching).
  family: lean
  min_objects: 3
  max_objects: 8
  visible_fraction: [0.4, 0.6]
  tolerance: 0.05
  workspace_center: [0.6, 0.0]
  workspace_half_extent: [0.14, 0.14]
  settle_seconds: 1.0
arm_kp: [800.0, 800.0, 800.0, 800.0, 800.0, 800.0, 800.0]
gripper_force_limit: 80.0
gripper_kp: 200.0
gripper_firm_force: 0.0
