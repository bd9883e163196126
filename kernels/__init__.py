"""Hand-written Warp kernels of ifg_warp (installed as ``ifg_warp.kernels``), one module per concern.

* :mod:`~ifg_warp.kernels.kinematics`: forward kinematics of the hand, its adjoint, points fixed on links;
* :mod:`~ifg_warp.kernels.sdf`: the signed mesh query (``@wp.func``s) and the batched SDF;
* :mod:`~ifg_warp.kernels.common`: what the energy kernels share (term table, ``ObjectBatch``, ``MeshQuery``);
* energy terms: :mod:`~ifg_warp.kernels.contacts` (E_dis, E_align, E_region),
  :mod:`~ifg_warp.kernels.force_closure` (E_fc), :mod:`~ifg_warp.kernels.penetration` (E_pen, E_table,
  E_scene), :mod:`~ifg_warp.kernels.self_collision` (E_spen, E_joints), :mod:`~ifg_warp.kernels.energy_total`;
* :mod:`~ifg_warp.kernels.optimizer_steps`: Adam, annealing, Metropolis, contact resampling;
* :mod:`~ifg_warp.kernels.raycast`: the renderer; :mod:`~ifg_warp.kernels.shade`: shaded pictures (key light,
  shadows, floor); :mod:`~ifg_warp.kernels.votes`: part masks, connected
  components, per-face votes; :mod:`~ifg_warp.kernels.thickness`: inward rays of the shape diameter function;
* :mod:`~ifg_warp.kernels.sim_schedule`: the simulation's per-step targets and tracking;
  :mod:`~ifg_warp.kernels.sim_start_check`: the start-collision check.

Every module exports one ``launch_<operation>`` function per operation (arguments: inputs first, then
outputs, then ``device``; shapes and units in its docstring); the kernels themselves are private
(``_<operation>_kernel``) and nothing outside this package launches them directly. ``@wp.func``s that
kernels of other modules call are public.
"""
