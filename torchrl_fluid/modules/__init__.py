"""Networks of the method: keyed MLPs, the context (parameter) encoder, online adaptation."""
from .adaptation import AdaptivePolicy
from .context_encoder import (
    ContextEncoder,
    GaussianProduct,
    kl_to_standard_normal,
    natural_to_moments,
    product_of_gaussians,
)
from .mlp import KeyedMLP, make_mlp
from .prefill import PrefillPolicy, ZeroAction, noisy_policy
from .velocity_autoencoder import (
    VelocityAEConfig,
    VelocityAutoencoder,
    load_autoencoder,
    save_autoencoder,
)

__all__ = [
    "AdaptivePolicy", "ContextEncoder", "GaussianProduct", "KeyedMLP", "kl_to_standard_normal",
    "make_mlp", "natural_to_moments", "noisy_policy", "PrefillPolicy", "product_of_gaussians", "ZeroAction",
    "VelocityAEConfig", "VelocityAutoencoder", "load_autoencoder", "save_autoencoder",
]
