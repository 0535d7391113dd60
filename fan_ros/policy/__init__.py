"""Policies (torch): models, checkpoints (safetensors + JSON metadata, no pickle), training, backends."""
