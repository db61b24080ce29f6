"""Robot-assisted physiotherapy after Ashary et al. and MIRA: segment online DTW, DFT features, fuzzy adaptation,
recurrent reference generation and a simulated subject."""
