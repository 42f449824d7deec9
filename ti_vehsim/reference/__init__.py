"""Reference implementations of the device step (test oracles and benchmark baselines)."""
