"""Telling configurations apart: preprocessing, the barycenter classifier, least squares, the
multiple-model likelihood, standard excitations."""
