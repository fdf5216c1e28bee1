"""Figures and animations (matplotlib, headless)."""
