# BiKC+ on the top camera, sized for this 2-core CPU: the state config's recipe (configs/state/bikc_plus.yaml:
# MLP networks with the noise-level input gain, N = 11, 20000 steps, reach-aligned sub-stages) with the
# paper's image input in small: the top camera at 72x96 (the cube is about 3x3 pixels), a ResNet-18 of
# width 8 trained from scratch with GroupNorm, and no object poses, so the policy sees the scene only
# through the camera. It exists so that image-only studies (the colour variant, task.variant=[colour])
# run here; the paper's image settings are configs/bikc_plus.yaml (a GPU's work).
base: ../state/bikc_plus.yaml
task:
  cameras: [top]
  resolution: [72, 96]
data:
  dart: 0.0            # the clean recording (the state recipe's DART-style Insertion demos are not measured with images)
keypose_predictor:
  encoder: {name: resnet18, width: 8, crop_ratio: 0.92, feature_dim: 64, use_state: true}
  use_object_state: false
  max_steps: 8000      # about 15 minutes a level here (8.9 steps/s; the state config's 20000 would take 40)
trajectory:
  encoder: {name: resnet18, width: 8, crop_ratio: 0.92, feature_dim: 64, use_state: true}
  use_object_state: false
  max_steps: 8000      # about 15 minutes a level here (8.6 steps/s; the state config's 20000 would take 40)
