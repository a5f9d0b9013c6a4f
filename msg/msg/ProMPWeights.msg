# The weight distribution of a multi-joint rhythmic ProMP (paper Eq. 1-9), as published by the
# PI^BB adapter and stored in model files. Weights are stacked joint by joint:
# w = [w_joint0(0..N-1), w_joint1(0..N-1), ...], so len(mean) = len(joint_names) * num_basis.

std_msgs/Header header

# Leg this weight set applies to ("left", "right"), or "" for all joints of the model.
string leg

# Joint names, in the order their weight blocks are stacked.
string[] joint_names

# Number of von Mises basis functions per joint (N) and their width h (paper Eq. 5, unitless).
uint32 num_basis
float64 basis_width

# Mean weight vector mu_w (rad: the basis is normalised, so weights carry the joint unit).
float64[] mean

# Covariance Sigma_w, row-major, len = len(mean)^2 (rad^2). Empty when not sent.
float64[] covariance

# Number of PI^BB updates applied since the offline model was learned.
uint32 update_count

# Monotonic version of this weight set (increments on every published change).
uint64 version

# Authentication (hexo_common/signing.py): the generator rejects unsigned, forged and replayed weights.
Signature signature
