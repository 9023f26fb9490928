"""Learning from episode data: system identification of ρ and the transition-uncertainty GP."""
