"""Pictures of motions for people: skeleton strips and trajectory plots (matplotlib)."""
