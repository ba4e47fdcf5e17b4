"""Pictures, drawn with matplotlib (no ROS); the core draws none.

* :mod:`.run_plot`: a run folder's vehicle input, setpoints and measured joints;
* :mod:`.animation`: a run folder as a 3D animation (MP4, GIF);
* :mod:`.evaluation_plot`: a cueing evaluation, vehicle against platform, perceived;
* :mod:`.synthesis_plot`: a four-bar design, its head centre and the Pareto front.
"""
