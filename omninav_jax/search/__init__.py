"""The target-search factor P(T_t | M_t, Y_1:t, Q) (paper Section EE).

cooccurrence   q(k_i, k_j) = P(k_j | k_i) from image-level annotations; the shipped commonsense table
region_belief  DA-RPA, noisy-OR prior, exploration progress η_r, negative-evidence posterior
geodesic       8-connected shortest-path distance on the grid (raster sweeps)
frontier       frontier score and selection, "exhausted" when nothing is reachable
query          QueryGraph; offline grammar, LLM protocol, sequential targets
confirm        constraint satisfaction, dual-source fusion α(N_obs), the E-E transition
colour, taxonomy  CIEDE2000 colour distance; WordNet path similarity (materials, shapes)
params         SearchConfig (static sizes), SearchParams (numbers, ablations, baselines)
"""
