# ResNet-18 from scratch, GroupNorm (paper Sec. IV-E). Swap with trajectory.encoder=@configs/encoder/state.yaml
name: resnet18
width: 64
crop_ratio: 0.92
feature_dim: 256
use_state: true
