"""The closed-loop simulator: maps, camera rendering, robot motion, trials."""
