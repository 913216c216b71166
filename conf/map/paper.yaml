# The topological maps (Section 4.2 / 5.3): a 14-node PC-GWR and a 36-node HD-GWR. Every value is
# the schema's default: `MapConfig` and `GWRConfig` in navhrl/config/perception.py say what each
# one does (`navhrl --cfg job` prints them all).
