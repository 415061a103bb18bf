"""The compiled physics: grid and walls, the model's terms, the noise, neighbour lists, the
stochastic Heun integrator, the tracer and the step that orders them (ROS-free, no I/O).

The kernel cache's locator is installed here, before any kernel module is imported: numba
picks a kernel's cache directory when the kernel is decorated."""

from jelly_sim_node.physics import kernel_cache

kernel_cache.install()
