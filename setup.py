"""Installable package for HOGAN in pure PyTorch (see README.md)."""
from setuptools import find_packages, setup

setup(
    name="hogan",
    version="0.1.0",
    description="HOGAN (hand-object interaction image generation, NeurIPS 2022) in pure PyTorch",
    python_requires=">=3.9",
    packages=find_packages(include=["hogan", "hogan.*"]),
    include_package_data=True,
    install_requires=[
        "torch>=2.1,<2.15",
        "torchvision>=0.16,<0.30",
        "numpy>=1.24",
        "scipy>=1.10",
        "trimesh>=4.0",
        "opencv-python-headless>=4.8",
        "lpips>=0.1.4",
        "pytorch-fid>=0.3.0,<0.4",
        "pyyaml>=6.0",
        "tqdm>=4.60",
        "pillow>=9.0",
        "xatlas>=0.0.9",
        "ai-edge-litert>=1.2,<3",
    ],
    extras_require={
        # The studio (python -m hogan.apps.studio) and its browser test come with the dev install.
        "dev": ["pytest>=7.0", "smplx==0.1.28", "gradio>=6.33,<7", "playwright>=1.66,<2"],
        "studio": ["gradio>=6.33,<7", "playwright>=1.66,<2"],
    },
)
