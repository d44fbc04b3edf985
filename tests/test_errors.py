"""Every error type of the project derives from its package's base (and from ValueError for bad values)."""

import importlib

import pytest

from loihi_constraints.errors import LoihiError
from models.errors import ModelError
from plant.errors import PlantError

MODEL_ERRORS = [
    ("models.adaptation", "AdaptationError"),
    ("models.closed_loop", "ClosedLoopConfigError"),
    ("models.controller_snn", "ControllerParameterError"),
    ("models.fast_vision", "FastEngineError"),
    ("models.hough_cpu", "CpuHoughError"),
    ("models.hough_snn", "HoughNetworkError"),
    ("models.kalman", "KalmanFilterError"),
    ("models.metrics", "MetricsError"),
    ("models.principal_axis", "PrincipalAxisError"),
    ("models.trials", "TrialError"),
    ("models.value_coding", "ValueCodingError"),
    ("models.vision_accuracy", "VisionAccuracyError"),
]


@pytest.mark.parametrize("module, name", MODEL_ERRORS)
def test_model_errors_share_one_base(module, name):
    error = getattr(importlib.import_module(module), name)
    assert issubclass(error, ModelError) and issubclass(error, ValueError)
    assert not issubclass(error, (PlantError, LoihiError))


def test_one_model_error_is_caught_by_the_base():
    from models.hough_snn import HoughParameters

    with pytest.raises(ModelError, match="n_theta"):
        HoughParameters(n_theta=0)
