"""The grasp skill: repertoires, adaptation, filtering, planning, behaviours and QD training."""
