"""Run folders and what is computed from them.

* :mod:`.run_folder`: the layout of a run folder, written and read
* :mod:`.manoeuvres`: built-in test drives and recorded drive files
* :mod:`.evaluation`: cueing fidelity through the vestibular models
* :mod:`.run_evaluation`: scores of a recorded run: the cueing and the platform's tracking
* :mod:`.replay_check`: whether a replay of a run reproduces its joint states
"""
