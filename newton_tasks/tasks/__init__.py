"""The task implementations; ids are registered in ``newton_tasks.registry``."""
