"""The digital twin: the true plant, disturbances, and rendered camera images."""
