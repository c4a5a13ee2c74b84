"""QD training of grasp repertoires: genome, evaluation in simulation, ME-scs and baselines, parallel workers."""
