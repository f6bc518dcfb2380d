"""Small programs to copy: a grasp source (``custom_detector``), a planner
(``custom_planner``)."""
