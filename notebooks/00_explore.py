# ---
# jupyter:
#   jupytext:
#     cell_metadata_filter: tags,-all
#     notebook_metadata_filter: kernelspec,-jupytext.text_representation
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %%

# %% [markdown]
# # Explore variable-spot IBF by hand (teaching)
#
# A line of 300 mm is scanned at a **constant speed** while the diaphragm changes the
# spot's width $\Phi_1$. Set $\Phi_1$ at a few points along the line (sliders), the scan
# speed, the fixed width $\Phi_2$ and the etch rate, and watch (a) the removal function
# (eq. 3: narrower and weaker as the aperture closes), (b) the aperture profile and whether
# the diaphragm's motor (Table 1: 0.6 mm/s, 0.03 mm/s$^2$) can follow it, (c) the track of
# the removal function in the (s, t) plane (fig. 3b), and (d) the removal
# $R(s) = r_{etch} T_{etch}(s)$ (eqs. 4-5) against the fig. 5 target.
#
# Things to try: close the aperture in the middle and see the removal drop like
# $\Phi_1^2$; scan faster and see every removal fall like $1/v$; make the profile steep
# and see the motor's limits turn the title red. Executed without a browser (`make
# reproduce`, which runs it through papermill) the notebook draws the static figure for
# the values below and builds no widgets.

# %% tags=["parameters"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
control_phi1_mm = None
n_controls = 7
v_scan_mm_s = 1.1
phi2_mm = 36.0
r_etch_nm_s = 1.0
interactive = True

# %%
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import display

from vsibf.core import TABLE1
from vsibf.figures import save_figure
from vsibf.figures.explore import fig00_explore
from vsibf.line import aperture_guess_mm, fig5_demo_target, hand_set_line, headless

lim = TABLE1.limits
s = np.arange(0.0, 300.5, 1.0)
target_s = fig5_demo_target(s)
if control_phi1_mm is None:  # start from the plateau inversion of the target (eq. 4)
    cs = np.linspace(0.0, 300.0, n_controls)
    control_phi1_mm = aperture_guess_mm(
        np.interp(cs, s, target_s), v_scan_mm_s, phi2_mm, lim.phi_max_mm, lim
    ).round(1)


def draw(phis, v, phi2, rate):
    line = hand_set_line(phis, v_scan_mm_s=v, phi2_mm=phi2, r_etch_nm_s=rate, limits=lim)
    return fig00_explore(line, target_nm=rate * target_s)


fig = draw(control_phi1_mm, v_scan_mm_s, phi2_mm, r_etch_nm_s)
save_figure(fig, "fig00_explore", figures_dir)

# %% [markdown]
# ## Turn the knobs (JupyterLab: `make lab`)

# %%
if interactive and not headless():  # the runner (papermill) has no frontend for widgets
    import ipywidgets as widgets

    def knob(value, lo, hi, step, label):
        return widgets.FloatSlider(
            value=float(value),
            min=lo,
            max=hi,
            step=step,
            description=label,
            continuous_update=False,
            style={"description_width": "initial"},
        )

    controls_mm = np.linspace(0.0, 300.0, len(control_phi1_mm))
    knobs = [
        knob(p, lim.phi_min_mm, lim.phi_max_mm, 0.5, f"Φ1 @ {c:.0f} mm")
        for c, p in zip(controls_mm, control_phi1_mm)
    ]
    v_knob = knob(v_scan_mm_s, 0.2, 3.0, 0.05, "v (mm/s)")
    w_knob = knob(phi2_mm, 6.0, lim.phi_max_mm, 1.0, "Φ2 (mm)")
    r_knob = knob(r_etch_nm_s, 0.2, 3.0, 0.1, "rate (nm/s)")

    def update(v, phi2, rate, **phis):
        draw([phis[f"p{i}"] for i in range(len(knobs))], v, phi2, rate)
        plt.show()

    out = widgets.interactive_output(
        update,
        {"v": v_knob, "phi2": w_knob, "rate": r_knob, **{f"p{i}": k for i, k in enumerate(knobs)}},
    )
    display(widgets.HBox([widgets.VBox(knobs), widgets.VBox([v_knob, w_knob, r_knob])]), out)
