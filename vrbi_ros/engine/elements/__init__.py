"""Element matrices as pure functions: twin rail, 3-D bridge beam, ballast coupling,
semi-infinite rail ends.  Each returns local matrices in the engine DOF order
(u, v, w, theta, phi, psi) per node.
"""
