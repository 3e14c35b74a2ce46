"""salctl: multi-domain, multi-task SAC with a Shared, domain-Agnostic, Latent (SAL) policy.

Kept import-light on purpose: `salctl --help` must not import torch or MuJoCo.
"""

__version__ = "0.1.0"
