"""growsnn_torch: the constructive spiking network of Huemer, Elizondo & Gongora as tensor tables."""
