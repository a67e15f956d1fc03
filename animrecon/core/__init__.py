"""Pure math on tensors: rotations, cameras, kinematics and skinning, Procrustes, metrics.

Nothing here reads files or prints. Functions take leading batch dims (``...``) and work in
float32 and float64 on CPU and CUDA.
"""
