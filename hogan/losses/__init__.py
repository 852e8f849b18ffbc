"""HOGAN training objectives (paper Eq. 8-10): LSGAN, reconstruction, perceptual, mask supervision."""
from hogan.losses.gan import d_loss_lsgan, g_loss_lsgan, lsgan_fake_term, lsgan_real_term
from hogan.losses.masks import binary_cross_entropy, mask_bce_loss, tv_loss
from hogan.losses.objective import (
    LossConfig,
    compute_discriminator_loss,
    compute_generator_losses,
    reconstruction_l1,
)
from hogan.losses.perceptual import (
    PERCEPTUAL_BACKENDS,
    VGG19_FILE,
    VGG19_LAYER_WEIGHTS,
    PerceptualFallbackWarning,
    PerceptualLoss,
    VGG19Features,
    feature_matching_loss,
    load_vgg19_features,
    vgg19_feature_layers,
    vgg19_state_dict_shapes,
)

__all__ = [
    "d_loss_lsgan", "g_loss_lsgan", "lsgan_fake_term", "lsgan_real_term",
    "binary_cross_entropy", "mask_bce_loss", "tv_loss",
    "LossConfig", "compute_discriminator_loss", "compute_generator_losses", "reconstruction_l1",
    "PERCEPTUAL_BACKENDS", "VGG19_FILE", "VGG19_LAYER_WEIGHTS", "PerceptualFallbackWarning", "PerceptualLoss",
    "VGG19Features", "feature_matching_loss", "load_vgg19_features", "vgg19_feature_layers",
    "vgg19_state_dict_shapes",
]
