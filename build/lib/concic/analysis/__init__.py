"""Analysis layer: characterisation, root loci, sensitivity and model-vs-MuJoCo comparison."""
