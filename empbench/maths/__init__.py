"""The maths every estimator is scored with: channel capacities (water-filling, Blahut-Arimoto, Gaussian mixtures),
action alphabets and the shared metrics."""
