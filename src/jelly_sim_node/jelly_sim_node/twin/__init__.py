"""The twin library: the simulator learning a tank from its tracks (``fit``), starting from an
observed frame (``assimilation``) and forecasting it (``forecast``). ROS-free: the nodes in
``ros/`` and the commands in ``apps/`` call it."""
