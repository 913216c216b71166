# Phase-separated exploration (Section 4.1 / 5.2): 8000 turning and 10000 forward frames. Every
# value is the schema's default: `ExploreConfig` in navhrl/config/world.py says what each one does
# (`navhrl --cfg job` prints them all). `experiment=laptop` collects fewer forward frames.
