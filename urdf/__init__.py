"""The shipped robot descriptions (URDF + roles TOML), installed as the package ``biped_slide.robots``."""
