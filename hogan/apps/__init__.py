"""The applications: the pose-transfer demo and the object texture editor (``python -m hogan.apps.<name>``)."""
