"""Objectives: the Epps-Pulley statistic, SIGReg / Lambda-Reg regularisers and TorchRL losses."""

from .functional import (
    Quadrature,
    epps_pulley_statistic,
    expected_statistic,
    expected_statistic_derivative,
    expected_statistic_minimizer,
    expected_statistic_second_derivative,
    lewm_quadrature,
    sample_directions,
)
from .lambdareg import LambdaRegLoss, check_one_trajectory_per_slice, slice_embeddings, unflatten_slices
from .lewm import LeWMLoss, prediction_loss
from .open_loop import open_loop_loss
from .regularizers import GaussianTarget, LambdaReg, SIGReg

__all__ = [
    "Quadrature",
    "epps_pulley_statistic",
    "expected_statistic",
    "expected_statistic_derivative",
    "expected_statistic_minimizer",
    "expected_statistic_second_derivative",
    "lewm_quadrature",
    "sample_directions",
    "LambdaRegLoss",
    "LeWMLoss",
    "prediction_loss",
    "open_loop_loss",
    "check_one_trajectory_per_slice",
    "slice_embeddings",
    "unflatten_slices",
    "GaussianTarget",
    "LambdaReg",
    "SIGReg",
]
