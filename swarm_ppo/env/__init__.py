"""The batched swarm environment: state and step with the paper's reward, observations, shaping potentials, and the
independent reference it is tested against."""
