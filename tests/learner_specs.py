"""Tiny domains and networks shared by the network and learner tests."""

from salctl.config import NetConfig
from salctl.networks import DomainSpec

NUM_IDS = 5
MW = DomainSpec("mw", 39, 4, 3, ("mw/a", "mw/b", "mw/c"), (0, 1, 2))
FK = DomainSpec("fk", 62, 9, 3, ("fk/a", "fk/b", "fk/c"), (0, 3, 4))  # fk/a shares mw/a's ID
NET = NetConfig(
    translation_hidden=(16,),
    latent_dim=12,
    trunk_hidden=(10, 10),
    head_hidden=(8,),
    critic_hidden=(8, 8),
)
