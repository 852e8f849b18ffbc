"""HOGAN networks: generator streams, feature samplers, fusion, discriminator (paper §3.2).

Typical use::

    from hogan.models import GeneratorConfig, DiscriminatorConfig, build_generator, PatchDiscriminator
    G = build_generator(GeneratorConfig.preset("cpu"))
    D = PatchDiscriminator(DiscriminatorConfig.preset("cpu"))
    out = G(inputs)                      # inputs: GeneratorInputs
    logits = D(out.image, pose_condition(inputs.tgt))
"""
from hogan.models.blocks import UNet, count_parameters, init_weights
from hogan.models.config import (
    DISCRIMINATOR_PRESETS,
    GENERATOR_PRESETS,
    UPSAMPLE_KINDS,
    BackgroundStreamConfig,
    DiscriminatorConfig,
    FusionConfig,
    GeneratorConfig,
    HandStreamConfig,
    ObjectStreamConfig,
    SamplerConfig,
    UNetConfig,
    UNetWidths,
)
from hogan.models.discriminator import PatchDiscriminator
from hogan.models.generator import (
    FusionHeads,
    Generator,
    GeneratorOutput,
    SingleStreamGenerator,
    build_generator,
    coarse_composite,
    fuse,
)
from hogan.models.fill import push_pull_fill
from hogan.models.inputs import GeneratorInputs, PoseMaps, make_dummy_inputs, pose_condition, pose_condition_channels
from hogan.models.sampler import (
    SAMPLER_KINDS,
    SAMPLERS,
    AttentionSampler,
    BilinearSampler,
    FeatureSampler,
    NoSampler,
    build_sampler,
    register_sampler,
)
from hogan.models.spade import SPADE, AdaptiveNorm
from hogan.models.streams import BackgroundStream, HandStream, HandStreamOutput, ObjectStream

__all__ = [
    "UNet", "count_parameters", "init_weights",
    "DISCRIMINATOR_PRESETS", "GENERATOR_PRESETS", "UPSAMPLE_KINDS", "BackgroundStreamConfig",
    "DiscriminatorConfig", "FusionConfig", "GeneratorConfig", "HandStreamConfig", "ObjectStreamConfig",
    "SamplerConfig", "UNetConfig", "UNetWidths",
    "PatchDiscriminator",
    "FusionHeads", "Generator", "GeneratorOutput", "SingleStreamGenerator", "build_generator",
    "coarse_composite", "fuse",
    "GeneratorInputs", "PoseMaps", "make_dummy_inputs", "pose_condition", "pose_condition_channels",
    "SAMPLER_KINDS", "SAMPLERS", "AttentionSampler", "BilinearSampler", "FeatureSampler", "NoSampler", "build_sampler",
    "register_sampler",
    "SPADE", "AdaptiveNorm",
    "BackgroundStream", "HandStream", "HandStreamOutput", "ObjectStream",
    "push_pull_fill",
]
