"""The night-time NEE case study: data, models, training, evaluation and real gap-filling."""
