"""The formulation floor: the planning problem written once (data, curves, kernel,
model, objectives, the Drake program, quality, replanning, the plant)."""
