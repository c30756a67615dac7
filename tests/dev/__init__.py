"""Tests of the development tooling (deploy/dev): the dependency lock."""
