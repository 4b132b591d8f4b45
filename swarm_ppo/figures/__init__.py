"""Episode figures and GIFs, training curves and seed bands."""
