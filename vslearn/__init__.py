"""vslearn: learn pass-and-shoot behaviour from robot camera logs.

Image features -> CVA local predictive models (l/AIC search) -> modular Q-learning.
Every CLI stage is a thin wrapper over a library function in :mod:`vslearn.stages`.
"""

__version__ = "0.1.0"
