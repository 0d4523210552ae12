"""TORCS steering case study: raw logs -> canonical table -> models -> live driving -> report."""
