"""flowcore's own operators, registered under the ``flowcore.operators`` entry points (``pyproject.toml``).

Each operator is a method and an adapter. The method is a plain class (or function) that knows nothing of flowcore,
usable in a notebook; it keeps the name of what it is (``JointPDController``, ``ArmSimulator``, ``INDCNN``,
``KalmanFusion``). The adapter is the thin :class:`flowcore.Operator` around it. One naming rule, for every
operator here:

- the operator of type ``foo_bar`` (its name in a pipeline's YAML) is the class ``FooBarOperator``, its
  parameters ``FooBarParams``; an acronym is written as the method writes it (``in_dcnn``: ``INDCNNOperator``,
  ``sodtw``: ``SODTWOperator``, ``dft_features``: ``DFTFeaturesOperator``);
- it lives in ``foo_bar_op.py``, beside the method's module ``foo_bar.py`` (or package ``foo_bar/``); where there is
  no ``foo_bar_op.py`` it is at the end of ``foo_bar.py``, after its method (``joint_map``, ``joint_pd``,
  ``joint_targets``, ``replay``).

Where a module is not named after its type, :mod:`operators.basic` holds ``generator``, ``map`` and ``print`` (no
method apart); ``mujoco``'s method is :mod:`operators.mujoco_sim` (``mujoco_op.py`` is its adapter);
``subject_model``'s is :mod:`operators.physio.subject`; ``elm`` (``ELMOperator``) is beside ``broad_net`` in
:mod:`operators.teaching.broad_net_op`, as its method is beside ``BroadNet``. ``flow operators NAME`` prints an
operator's class with its ports and parameters.
"""
