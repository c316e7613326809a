"""Integrations of FG-EQA with other toolkits (LeRobot: ``integrations/lerobot``)."""
