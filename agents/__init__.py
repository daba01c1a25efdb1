"""Agents for SafflowerPick-v0: the scripted reach-to-pick policy, SB3 training and evaluation."""
