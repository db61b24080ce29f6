"""Human-like elbow swivel angle from the hand pose: the IN-DCNN method and its baselines (``in_dcnn``), and the
``in_dcnn`` operator around them (``in_dcnn_op``)."""
