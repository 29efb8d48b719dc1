"""DDPG + HER agent (networks, normalizer, replay, HER sampler, losses)."""
