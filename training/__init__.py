"""Training and evaluation of the spiking tracker (imports tracker/, never companion/)."""
