"""flowcore's own operators, registered under the ``flowcore.operators`` entry points."""
