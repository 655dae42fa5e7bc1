"""Torch building blocks for the learned estimators: networks, checkpoints and the training base. Imports torch: import
only where torch is needed."""
