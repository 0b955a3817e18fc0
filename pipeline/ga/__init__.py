"""The optimiser stage: Fourier-chromosome GA (the paper's) and CMA-ES."""
