"""V-formation games: model, players and statistical model checking."""
