"""vlwip_jax: modelling, planning and control of wheel-legged jumping robots in JAX.

Implements the Variable-Length Wheeled Inverted Pendulum of Dinev et al.,
"Modeling and Control of a Hybrid Wheeled Jumping Robot" (IROS 2020).
"""

from vlwip_jax.model import contact, dynamics, terrain
from vlwip_jax.model.contact import ContactParams
from vlwip_jax.model.params import ParameterError, VLWIPParams, default_params

__version__ = "0.1.0"

__all__ = [
    "VLWIPParams", "ParameterError", "default_params", "ContactParams",
    "dynamics", "contact", "terrain", "__version__",
]
