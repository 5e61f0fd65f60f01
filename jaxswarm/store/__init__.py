"""Run folders (write and read), checkpoints and atomic files: below the runner and analysis."""
