"""Every error type of the project derives from its package's base (and from ValueError for bad values)."""

import importlib

import pytest

from loihi_constraints.errors import LoihiError
from models.errors import ModelError
from plant.errors import PlantError

MODEL_ERRORS = [
    ("models.experiments.adaptation", "AdaptationError"),
    ("models.loop.closed_loop", "ClosedLoopConfigError"),
    ("models.control.controller_snn", "ControllerParameterError"),
    ("models.engine.common", "FastEngineError"),
    ("models.vision.hough_cpu", "CpuHoughError"),
    ("models.vision.hough_snn", "HoughNetworkError"),
    ("models.vision.kalman", "KalmanFilterError"),
    ("models.loop.metrics", "MetricsError"),
    ("models.vision.principal_axis", "PrincipalAxisError"),
    ("models.loop.trials", "TrialError"),
    ("models.control.value_coding", "ValueCodingError"),
    ("models.experiments.vision_accuracy", "VisionAccuracyError"),
]


@pytest.mark.parametrize("module, name", MODEL_ERRORS)
def test_model_errors_share_one_base(module, name):
    error = getattr(importlib.import_module(module), name)
    assert issubclass(error, ModelError) and issubclass(error, ValueError)
    assert not issubclass(error, (PlantError, LoihiError))


def test_one_model_error_is_caught_by_the_base():
    from models.vision.hough_snn import HoughParameters

    with pytest.raises(ModelError, match="n_theta"):
        HoughParameters(n_theta=0)
