# torchrl's CSVLogger: one file per scalar under <run>/logs (besides episodes.csv)
backend: csv
