"""Learning from the engine: the Gymnasium env, training wrappers, the features extractor, optimisers as
policies, trained policies as trackers, and training.

Importing this layer sets ``OMP_WAIT_POLICY=PASSIVE`` unless it is already set, before PyTorch loads here: GNU
OpenMP's threads (PyTorch's) otherwise spin while they wait for work, and beside one busy process two of them train
and act about twice as slowly as one (measured: README "Threads that do not spin"). It has no effect on a PyTorch
imported before silenv's learning layer; set the variable yourself there.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
