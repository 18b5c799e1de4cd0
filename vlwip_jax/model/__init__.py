"""The robot model: parameters, equations of motion, contact, terrain and the
named state layout. Pure ``jax.numpy``; imports nothing else of the package."""

from vlwip_jax.model import contact, dynamics, reduced, state, terrain
from vlwip_jax.model.contact import ContactParams
from vlwip_jax.model.params import ParameterError, VLWIPParams, default_params

__all__ = ["VLWIPParams", "ParameterError", "default_params", "ContactParams",
           "contact", "dynamics", "reduced", "state", "terrain"]
