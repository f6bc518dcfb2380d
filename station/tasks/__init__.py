"""The tasks as episode functions of the runner -- ``single:run_episode`` (one target),
``retrieve:run_retrieval``, ``clear:run_round`` (clear the table) -- with one config base
(``config.TaskConfig``), the method registry (``methods``: what ``--methods`` accepts and
how a grasp source is built), the attempt loop they share (``attempts``) and the names of
before (``legacy``)."""
