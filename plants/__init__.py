"""The controlled systems: pole balancing, acrobot, mountain car, activation patterns."""
