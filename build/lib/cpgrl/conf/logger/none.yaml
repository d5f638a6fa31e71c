# episodes.csv only (the default: the run's own table of every episode)
backend: none
