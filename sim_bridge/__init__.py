"""The world outside the drone's computer: simulator, rendered camera, SITL bridge."""
