"""TorchRL transforms of firl-torchrl."""
