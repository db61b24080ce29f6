"""Human-like elbow swivel: the angle's one definition on a human arm (``human_arm``), its prediction from the hand
pose by IN-DCNN and its baselines (the package ``in_dcnn``, with the ``in_dcnn`` operator in ``in_dcnn_op``), and a
robot arm's null-space control to it (``swivel_control``, with the ``swivel_control`` operator in
``swivel_control_op``)."""
