"""From a target shape to pixels: RBF warps, the face-aware warp with its mouth and eye layers, synthesis and its
evaluation."""
