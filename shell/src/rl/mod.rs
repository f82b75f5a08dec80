//! Reinforcement-learning algorithms over the environments and the NN engine: the replay buffer,
//! SAC, and (later) the model-based loop shared by MBPO, BMPO, USB-PO and DEMBPO.
