"""System identification: CVA local predictive models and the paper's l/AIC search."""

from vslearn.sysid.channels import DegenerateChannelError
from vslearn.sysid.cva import CVA, InsufficientData, n_parameters
from vslearn.sysid.model_file import load_model
from vslearn.sysid.search import CVASearch
from vslearn.sysid.validate import fit_percent, nrmse

__all__ = [
    "CVA",
    "CVASearch",
    "DegenerateChannelError",
    "InsufficientData",
    "fit_percent",
    "load_model",
    "n_parameters",
    "nrmse",
]
