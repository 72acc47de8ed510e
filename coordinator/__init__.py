"""The coordinator: decides which games to play and folds their results."""
