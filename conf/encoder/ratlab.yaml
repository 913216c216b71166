# The place- and head-direction-cell networks (Section 4.1, Figure 1): RatLab's hierarchical SFA
# with an ICA layer on top. Every value is the schema's default: `EncoderConfig` in
# navhrl/config/perception.py says what each one does (`navhrl --cfg job` prints them all).
