"""FCNN training and the leave-one-subject-out study (of the FCNN, or of a causal TCN: `tcn.py`).

Public entries: `train_model` (one FCNN, `trainer.py`), `run_study` (all LOSO folds x conditions
trained as one batched network, `study.py`; `StudyConfig.model` picks the FCNN or the TCN,
`tcn_batched.py`) and, for the deployment model, `deployment_split` and
`train_deployment_model` (`deployment.py`). `split_train_val` is the block-wise train/validation split
they all use.
"""

from __future__ import annotations

from toolchain.training.deployment import DeploySplit, deployment_split, train_deployment_model
from toolchain.training.split import split_train_val
from toolchain.training.study import StudyConfig, StudyResult, run_study
from toolchain.training.trainer import TrainConfig, TrainedModel, train_model

__all__ = ["DeploySplit", "StudyConfig", "StudyResult", "TrainConfig", "TrainedModel", "deployment_split",
           "run_study", "split_train_val", "train_deployment_model", "train_model"]
