"""Theory tests: one thread (the machine's two cores are shared), float64 everywhere."""

import torch

torch.set_num_threads(1)
