"""Held-out evaluation, open-loop replay, the controller factory and exp4's timing."""
