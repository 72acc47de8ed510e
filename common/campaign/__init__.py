"""A campaign: its model, its file, and the job specification that the coordinator hands
out and a worker's pre-flight checks."""
