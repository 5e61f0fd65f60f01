"""The environment (pure JAX): the grid, the UAVs' moves and rewards, tasks, observations."""
