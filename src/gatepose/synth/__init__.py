"""gatepose.synth: synthetic, labelled data rendered through the real camera model.

- :mod:`gatepose.synth.render`: the moderngl (headless EGL) renderer: ``Scene``,
  ``SceneGate``, ``Light``, ``Arena``, ``Box``, ``Sensor``, ``Renderer``, ``RenderResult``,
  ``encode_jpeg``, ``look_at``.
- :mod:`gatepose.synth.materials`, :mod:`gatepose.synth.textures`: surfaces, procedural
  textures and scikit-image's bundled sample pictures.
- :mod:`gatepose.synth.blur`: the thesis' random kernels and physical camera-motion blur.
- :mod:`gatepose.synth.scenes`: the random-scene generator (``generate_scenes``).
- :mod:`gatepose.synth.trajectories`, ``.track``, ``.mocap``, ``.flight``, ``.benchmark``:
  the flight simulator.

Nothing is imported here (importing the package costs nothing; moderngl is loaded only
when a Renderer first draws).
"""
