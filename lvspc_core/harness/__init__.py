"""What runs a learner and records it: runs, baselines, sweeps, records, resume, reports."""
