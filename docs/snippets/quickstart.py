import torch

from geomloss.photometric import masked_mean, photometric_error
from geomloss.se3 import pose_vec_to_matrix
from geomloss.warp import inverse_warp

B, H, W = 2, 128, 416
K = torch.tensor([[0.58 * W, 0.0, (W - 1) / 2], [0.0, 1.92 * H, (H - 1) / 2], [0.0, 0.0, 1.0]])
K = K.expand(B, 3, 3)  # the same intrinsics for both images of every pair
target, source = torch.rand(B, 3, H, W), torch.rand(B, 3, H, W)

depth = torch.full((B, 1, H, W), 10.0, requires_grad=True)  # your depth network's output
pose_vec = torch.zeros(B, 6)  # your pose network's [tx, ty, tz, rx, ry, rz]
pose_vec[:, 2] = 0.5  # half a metre forward
pose_vec.requires_grad_()

T_st = pose_vec_to_matrix(pose_vec)  # maps target-frame points into the source frame
warp = inverse_warp(source, depth, T_st, K)  # the source image seen from the target view (Eq. 1)
error = photometric_error(target, warp.image)  # per-pixel L1 + SSIM error, (B, 1, H, W)
loss = masked_mean(error, warp.valid)  # in bounds and in front of the source camera only
loss.backward()
print(f"loss {loss.item():.3f}, valid {warp.valid.float().mean().item():.0%}")
print(depth.grad.shape, pose_vec.grad.shape)
