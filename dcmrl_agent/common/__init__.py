"""The plumbing every stage shares: configs and presets, checkpoints and run directories, network
blocks, env construction and wrappers, the lockstep episode collector, CSV logs."""
