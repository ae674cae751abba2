"""Gymnasium environments of mrinav (installed as ``mrinav.envs``)."""
