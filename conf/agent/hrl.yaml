# The default recipe: the hierarchical agent (Section 4.3 / 5.4.1, Algorithm 1), H_DQN picking
# PC-GWR nodes as subgoals and L_DQN reaching them with the 8 compass moves. Every value is the
# schema's default: `AgentConfig` in navhrl/config/agent.py says what each one does and why
# (`navhrl --cfg job` prints them all). `agent=paper` and `agent=ddqn` change it.
