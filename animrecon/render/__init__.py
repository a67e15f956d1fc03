"""Differentiable rasterizers (pure torch; faster backends where installed)."""
