"""quadilc: quadrotor trajectory tracking with MPC feedback and iterative learning control."""

__version__ = "0.1.0"
