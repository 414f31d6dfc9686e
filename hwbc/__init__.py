"""hybrid-wbc command line and experiment layer (sits on robots, mpc, wbc and rl_residual)."""

from hwbc.runner import EpisodeSpec, make_controller, run_episode

__all__ = ["EpisodeSpec", "make_controller", "run_episode"]
