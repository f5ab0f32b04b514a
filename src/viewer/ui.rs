//! The overlay's controls: every scene key the lab's ImGui panel had, and ours, each with a
//! tooltip and a range the scene validation accepts. The panel edits the [`Scene`] in place;
//! the app sees a change by comparing scenes, and gets the rest as [`Action`]s.

use std::path::PathBuf;

use egui::{Color32, RichText, Slider, Ui};

use super::sources::Source;
use super::tf_editor::{self, TfEditor};
use crate::render::stride::Steps;
use crate::scene::{
    Classification, GradientFilter, GradientSource, Jitter, Mode, OpacityCorrection, Scene, Shading,
};

/// Something the panel asks the app to do.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Switch to the source with this index in [`Panel::sources`].
    Select(usize),
    /// Save the scene as JSON here.
    SaveScene(PathBuf),
    /// Write the storage image as PNG here.
    Screenshot(PathBuf),
    /// Put the camera back where the scene started.
    ResetCamera,
    /// Count the samples of the current image now.
    CountSamples,
}

/// Figures the overlay shows.
#[derive(Clone, Debug, Default)]
pub struct Figures {
    /// GPU ms of the last ray-march pass.
    pub march_ms: Option<f64>,
    /// Wall-clock ms of the last render, submit to fence (the real cost on a CPU device).
    pub march_wall_ms: Option<f64>,
    /// GPU ms of the last frame's blit and overlay.
    pub frame_ms: Vec<f64>,
    /// Window presents per second (smoothed), while frames are being drawn: panel-only
    /// redraws that reuse the last ray-marched image count too.
    pub fps: f64,
    /// Samples of the last full-quality image and its size.
    pub samples: Option<(u64, u32, u32)>,
    /// Size of the last rendered image (smaller than the window while interacting).
    pub render_size: (u32, u32),
    /// The adaptive steps the last render took, where its scene asked for them (SPEC 3b).
    pub adaptive: Option<Steps>,
    /// The render scale's divisor of each side, the render area it divides, and the frame-time
    /// target in ms ([`super::scale`]).
    pub scale: Option<(u32, (u32, u32), f64)>,
    /// Why the render is smaller than the scale asks: the ray state the GPU budget holds.
    pub ray_state_cap: Option<String>,
    /// The streamed volume's counts and the GPU budget ([`super::stream`]), if streamed.
    pub stream: Option<(crate::render::StreamStats, u64)>,
    /// Progressive refinement's state ([`super::refine::Refinement::describe`]), when it runs.
    pub refine: Option<String>,
    /// `integral_error`'s step for a paged view, where its scene asks for one.
    pub integral: Option<String>,
}

/// The panel's own state (what is not in the scene).
pub struct Panel {
    /// Show the panel at all (key `h`).
    pub visible: bool,
    /// Volume-selector entries.
    pub sources: Vec<Source>,
    /// The selected entry, if the current volume is one of them.
    pub selected: Option<usize>,
    /// What is loading now.
    pub loading: Option<String>,
    /// The last load or render error.
    pub error: Option<String>,
    /// The figures.
    pub figures: Figures,
    /// Dynamic resolution ([`super::scale`]): a reduced render scale while moving and while a
    /// streamed view sharpens.
    pub dynamic_resolution: bool,
    /// Double the step while dragging or zooming.
    pub interactive_double_step: bool,
    /// Keep the light at the eye.
    pub light_follows_camera: bool,
    /// Where "save scene" writes.
    pub save_path: String,
    /// Where "screenshot" writes.
    pub screenshot_path: String,
    /// The transfer-function editor.
    pub tf: TfEditor,
    /// Histogram of the loaded volume's normalized values.
    pub histogram: Option<Vec<u32>>,
    /// The panel's width in points as last drawn (0 when hidden): the render area is the window
    /// minus this when the panel docks ([`crate::viewer`]'s layout rule).
    pub width_points: f32,
}

/// The panel's width in points when it first opens.
pub const PANEL_POINTS: f32 = 360.0;

/// The narrowest render area (points) the panel docks beside; in a narrower window it floats.
pub const MIN_AREA_POINTS: f32 = 160.0;

impl Panel {
    /// A panel over `sources`.
    pub fn new(sources: Vec<Source>) -> Panel {
        Panel {
            visible: true,
            sources,
            selected: None,
            loading: None,
            error: None,
            figures: Figures::default(),
            dynamic_resolution: true,
            interactive_double_step: false,
            light_follows_camera: false,
            save_path: "scene.json".into(),
            screenshot_path: "vkvol-view.png".into(),
            tf: TfEditor::default(),
            histogram: None,
            width_points: 0.0,
        }
    }
}

fn rgb_edit(ui: &mut Ui, value: &mut [f64; 3], label: &str, tip: &str) {
    ui.horizontal(|ui| {
        let mut c = value.map(|v| v.clamp(0.0, 1.0) as f32);
        if ui
            .color_edit_button_rgb(&mut c)
            .on_hover_text(tip)
            .changed()
        {
            *value = c.map(f64::from);
        }
        ui.label(label).on_hover_text(tip);
    });
}

fn rgba_edit(ui: &mut Ui, value: &mut [f64; 4], label: &str, tip: &str) {
    ui.horizontal(|ui| {
        let mut c = value.map(|v| v.clamp(0.0, 1.0) as f32);
        if ui
            .color_edit_button_rgba_unmultiplied(&mut c)
            .on_hover_text(tip)
            .changed()
        {
            *value = c.map(f64::from);
        }
        ui.label(label).on_hover_text(tip);
    });
}

fn slider(
    ui: &mut Ui,
    value: &mut f64,
    range: std::ops::RangeInclusive<f64>,
    label: &str,
    tip: &str,
    log: bool,
) {
    ui.add(Slider::new(value, range).text(label).logarithmic(log))
        .on_hover_text(tip);
}

/// Draws the panel (a side panel of the frame's root `ui`) over `scene`; returns what the app
/// must do.
pub fn draw(root: &mut Ui, scene: &mut Scene, panel: &mut Panel) -> Vec<Action> {
    let mut actions = Vec::new();
    if !panel.visible {
        panel.width_points = 0.0;
        return actions;
    }
    let shown = egui::Panel::left("vkvol controls")
        .resizable(true)
        .default_size(PANEL_POINTS)
        .show(root, |ui| {
            egui::ScrollArea::vertical().show(ui, |ui| {
                ui.heading("vkvol");
                figures(ui, panel, &mut actions);
                source_section(ui, scene, panel, &mut actions);
                render_section(ui, scene, panel);
                egui::CollapsingHeader::new("Transfer function")
                    .default_open(true)
                    .show(ui, |ui| {
                        tf_editor::draw(ui, scene, &mut panel.tf, panel.histogram.as_deref());
                    });
                clip_section(ui, scene);
                ui.collapsing("Shading (DVR)", |ui| shade_section(ui, scene));
                ui.collapsing("Isosurface, material and light", |ui| {
                    iso_section(ui, scene, panel)
                });
                camera_section(ui, scene, panel, &mut actions);
                files_section(ui, panel, &mut actions);
            });
        });
    panel.width_points = shown.response.rect.right().max(0.0);
    actions
}

fn figures(ui: &mut Ui, panel: &Panel, actions: &mut Vec<Action>) {
    let f = &panel.figures;
    let ms = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2} ms"));
    ui.label(format!(
        "GPU: ray march {}  blit {}  overlay {}",
        ms(f.march_ms),
        ms(f.frame_ms.first().copied()),
        ms(f.frame_ms.get(1).copied())
    ))
    .on_hover_text(
        "GPU time of each pass, from timestamp queries (the blit's includes waiting for the \
         swapchain image); the ray march's is from the last frame that had one. Each timestamp \
         is followed by a spare one, which makes lavapipe take it at once, so the march's \
         stamps bracket it there too",
    );
    ui.label(format!("ray march wall clock {}", ms(f.march_wall_ms)))
        .on_hover_text(
            "From the ray march frame's submission to its fence, as the CPU sees it (that frame's \
             blit and overlay included)",
        );
    ui.horizontal(|ui| {
        ui.label(format!(
            "{:.1} presents/s  image {}x{}",
            f.fps, f.render_size.0, f.render_size.1
        ))
        .on_hover_text(
            "Window presents per second while drawing, counting those that redraw the panel over \
             the last ray-marched image without marching again (so it can pass 1000 / the ray \
             march's ms); the size of the last render",
        );
        if ui
            .small_button("count samples")
            .on_hover_text("Read back the per-pixel sample counts now")
            .clicked()
        {
            actions.push(Action::CountSamples);
        }
    });
    if let Some((divisor, (w, h), target)) = f.scale {
        ui.label(format!(
            "render scale {} ({}x{} of {w}x{h}), frame target {target:.0} ms",
            super::scale::RenderScale::describe(divisor),
            f.render_size.0,
            f.render_size.1
        ))
        .on_hover_text(
            "Dynamic resolution: while the view moves, the scale whose measured cost fits the \
             frame-time target (VKVOL_VIEW_FRAME_MS); a streamed view starts at the smallest and \
             halves the divisor each time a frame at it is complete, up to full scale",
        );
    }
    if let Some(cap) = &f.ray_state_cap {
        ui.label(RichText::new(cap).color(Color32::YELLOW));
    }
    if let Some((n, w, h)) = f.samples {
        ui.label(format!(
            "{n} samples per frame ({:.1} per pixel)",
            n as f64 / (f64::from(w) * f64::from(h)).max(1.0)
        ))
        .on_hover_text(
            "Counted by reading back the per-pixel counts once the image settles (after each \
             full-quality render), not every frame",
        );
    }
    if let Some(steps) = f.adaptive {
        ui.label(format!("adaptive steps: {}", steps.describe()))
            .on_hover_text(
                "What the adaptive bound bought this view: the longest step whose probe (the frame \
             at a quarter of its size) stays within the bound of the lattice image, the per-brick \
             scheme where it pays, or the lattice where no longer step held the bound. While the \
             view moves it keeps the last probed scene's steps",
            );
    }
    if let Some((stats, gpu_budget)) = &f.stream {
        super::stream::figures(ui, stats, *gpu_budget);
    }
    if let Some(t) = &f.integral {
        ui.label(t);
    }
    if let Some(r) = &f.refine {
        ui.label(r).on_hover_text(super::refine::HOVER);
    }
    if let Some(l) = &panel.loading {
        ui.label(RichText::new(format!("loading {l} ...")).color(Color32::YELLOW));
    }
    if let Some(e) = &panel.error {
        ui.label(RichText::new(e).color(Color32::LIGHT_RED));
    }
}

fn source_section(ui: &mut Ui, scene: &mut Scene, panel: &mut Panel, actions: &mut Vec<Action>) {
    let current = panel
        .selected
        .and_then(|i| panel.sources.get(i))
        .map_or("(opened file)".to_string(), |s| s.label.clone());
    egui::ComboBox::from_label("volume")
        .selected_text(current)
        .width(200.0)
        .show_ui(ui, |ui| {
            for (i, s) in panel.sources.iter().enumerate() {
                if ui
                    .selectable_label(panel.selected == Some(i), &s.label)
                    .clicked()
                {
                    actions.push(Action::Select(i));
                }
            }
        })
        .response
        .on_hover_text(
            "Volume files of the folder and the scene presets; loaded in the background on \
             first use",
        );
    ui.horizontal(|ui| {
        let tip = "DVR composites the transfer function; MIP shows the maximum; Iso shades the \
                   first surface above the isovalue";
        ui.radio_value(&mut scene.render.mode, Mode::Dvr, "DVR")
            .on_hover_text(tip);
        ui.radio_value(&mut scene.render.mode, Mode::Mip, "MIP")
            .on_hover_text(tip);
        ui.radio_value(&mut scene.render.mode, Mode::Iso, "Iso")
            .on_hover_text(tip);
    });
}

fn render_section(ui: &mut Ui, scene: &mut Scene, panel: &mut Panel) {
    let r = &mut scene.render;
    let mut tf_on = r.classification == Classification::Tf;
    if ui
        .checkbox(&mut tf_on, "transfer function")
        .on_hover_text("Classify through the transfer function (off: gray, c = (d, d, d, d))")
        .changed()
    {
        r.classification = if tf_on {
            Classification::Tf
        } else {
            Classification::Gray
        };
    }
    ui.horizontal(|ui| {
        let tip = "Offset each ray's start (hides wood-grain): interleaved gradient noise or \
                   the blue-noise tile";
        ui.label("jitter").on_hover_text(tip);
        for (j, name) in [
            (Jitter::Off, "off"),
            (Jitter::Ign, "ign"),
            (Jitter::BlueNoise, "blue noise"),
        ] {
            ui.radio_value(&mut r.jitter, j, name).on_hover_text(tip);
        }
    });
    rgba_edit(
        ui,
        &mut r.color,
        "colour",
        "Multiplies the composited colour per channel",
    );
    slider(
        ui,
        &mut r.step,
        0.001..=0.1,
        "step",
        "Ray step in world units (the volume's half-size is 1)",
        true,
    );
    slider(
        ui,
        &mut r.intensity,
        0.0..=10.0,
        "intensity",
        "Multiplies the composited colour",
        false,
    );
    slider(
        ui,
        &mut r.threshold,
        0.0..=0.999,
        "threshold / isovalue",
        "Samples with d <= threshold add nothing; the isovalue in Iso mode",
        false,
    );
    slider(
        ui,
        &mut r.early_termination,
        0.5..=1.0,
        "early termination",
        "Stop a ray once its opacity reaches this",
        false,
    );
    ui.horizontal(|ui| {
        let mut on = r.opacity_correction.is_some();
        if ui
            .checkbox(&mut on, "opacity correction")
            .on_hover_text("alpha' = 1 - (1 - alpha)^(step / reference step)")
            .changed()
        {
            r.opacity_correction = on.then_some(OpacityCorrection {
                reference_step: 0.01,
            });
        }
        if let Some(oc) = &mut r.opacity_correction {
            ui.add(
                Slider::new(&mut oc.reference_step, 0.001..=0.1)
                    .logarithmic(true)
                    .text("ref. step"),
            )
            .on_hover_text("The step the transfer function's opacities are meant for");
        }
    });
    let can_preintegrate = r.mode == Mode::Dvr && r.classification == Classification::Tf;
    if !can_preintegrate {
        r.preintegrated = false;
    }
    ui.add_enabled(
        can_preintegrate,
        egui::Checkbox::new(&mut r.preintegrated, "pre-integration"),
    )
    .on_hover_text(
        "Integrate the transfer function between consecutive samples (a 256x256 table, \
         rebuilt when the TF or the step changes): far fewer samples for the same accuracy",
    )
    .on_disabled_hover_text("Pre-integration needs DVR mode with the transfer function on");
    if r.preintegrated {
        // Lighting and adaptive steps cannot be pre-integrated (SPEC 4b, 3b; the scene check).
        r.shading = None;
        r.adaptive_error = 0.0;
    }
    let mut adaptive = r.adaptive_error > 0.0;
    if ui
        .add_enabled(
            r.mode == Mode::Dvr && !r.preintegrated,
            egui::Checkbox::new(&mut adaptive, "adaptive steps"),
        )
        .on_hover_text(
            "Fewer samples where they cannot move the image by more than the bound (SPEC 3b), \
             1/255 by default: the longest step (up to 3 lattice steps) whose probe of the view \
             stays within the bound of the lattice image, or longer steps inside bricks where a \
             worst-case bound pays; else the lattice. The figures say which this view took",
        )
        .changed()
    {
        r.adaptive_error = if adaptive { 1.0 / 255.0 } else { 0.0 };
        if adaptive {
            // Not both (SPEC 3c): inside the renderer both set means per-region steps
            // against the integral (`scene::steps::regions`).
            r.integral_error = 0.0;
        }
    }
    if r.adaptive_error > 0.0 {
        slider(
            ui,
            &mut r.adaptive_error,
            0.0005..=0.05,
            "adaptive bound",
            "The largest change adaptive steps may make to a pixel (1/255 = one PNG level)",
            true,
        );
    }
    ui.horizontal(|ui| {
        ui.checkbox(&mut panel.dynamic_resolution, "dynamic resolution")
            .on_hover_text(
                "While dragging or zooming, render at the scale (1, 1/2, 1/4, 1/8 of each side) \
                 whose measured cost fits the frame-time target; a streamed view starts small \
                 and sharpens to full scale while still. Off: always full scale",
            );
        ui.checkbox(&mut panel.interactive_double_step, "2x step while moving")
            .on_hover_text("Double the step while dragging or zooming, refine when still");
    });
    rgb_edit(
        ui,
        &mut scene.background,
        "background",
        "Shows where rays see nothing",
    );
}

fn clip_section(ui: &mut Ui, scene: &mut Scene) {
    ui.collapsing("Clip plane", |ui| {
        let c = &mut scene.clip;
        ui.checkbox(&mut c.enabled, "enabled")
            .on_hover_text("Hide samples with a x + b y + c z + d > 0 (in the volume's frame)");
        let [a, b, cc, d] = c.plane;
        let len = (a * a + b * b + cc * cc).sqrt().max(1e-12);
        let n = [a / len, b / len, cc / len];
        let mut azimuth = n[2].atan2(n[0]).to_degrees();
        let mut elevation = n[1].clamp(-1.0, 1.0).asin().to_degrees();
        let mut offset = d / len;
        let mut changed = false;
        ui.horizontal(|ui| {
            changed |= normal_pad(ui, &mut azimuth, &mut elevation);
            ui.vertical(|ui| {
                changed |= ui
                    .add(Slider::new(&mut azimuth, -180.0..=180.0).text("azimuth"))
                    .on_hover_text("The normal's angle around the y axis, degrees")
                    .changed();
                changed |= ui
                    .add(Slider::new(&mut elevation, -90.0..=90.0).text("elevation"))
                    .on_hover_text("The normal's angle above the x-z plane, degrees")
                    .changed();
                changed |= ui
                    .add(Slider::new(&mut offset, -2.0..=2.0).text("offset"))
                    .on_hover_text("d: the plane passes through -d n")
                    .changed();
            });
        });
        if changed {
            let (az, el) = (azimuth.to_radians(), elevation.to_radians());
            c.plane = [el.cos() * az.cos(), el.sin(), el.cos() * az.sin(), offset];
        }
        ui.label(format!(
            "plane ({:.3}, {:.3}, {:.3}, {:.3})",
            c.plane[0], c.plane[1], c.plane[2], c.plane[3]
        ));
    });
}

/// A disc to drag the clip normal on: the dot is the normal's x-y projection, its z keeps its
/// sign (bright: towards +z). Returns whether it moved.
fn normal_pad(ui: &mut Ui, azimuth: &mut f64, elevation: &mut f64) -> bool {
    let size = 72.0;
    let (response, painter) =
        ui.allocate_painter(egui::vec2(size, size), egui::Sense::click_and_drag());
    let rect = response.rect;
    let centre = rect.center();
    let radius = size / 2.0 - 2.0;
    painter.circle_stroke(centre, radius, (1.0, Color32::GRAY));
    let (az, el) = (azimuth.to_radians(), elevation.to_radians());
    let n = [el.cos() * az.cos(), el.sin(), el.cos() * az.sin()];
    let p = centre + egui::vec2(n[0] as f32, -n[1] as f32) * radius;
    let front = n[2] >= 0.0;
    painter.line_segment([centre, p], (2.0, Color32::LIGHT_BLUE));
    painter.circle_filled(
        p,
        4.0,
        if front {
            Color32::LIGHT_BLUE
        } else {
            Color32::DARK_BLUE
        },
    );
    let response = response.on_hover_text(
        "Drag the clip plane's normal: x right, y up; the z sign stays (flip it with azimuth)",
    );
    if let Some(pos) = response.interact_pointer_pos()
        && (response.dragged() || response.clicked())
    {
        let v = (pos - centre) / radius;
        let (x, y) = (f64::from(v.x), f64::from(-v.y));
        let r2 = (x * x + y * y).min(1.0);
        let scale = if x * x + y * y > 1.0 {
            1.0 / (x * x + y * y).sqrt()
        } else {
            1.0
        };
        let (x, y) = (x * scale, y * scale);
        let z = (1.0 - r2).max(0.0).sqrt() * if front { 1.0 } else { -1.0 };
        *azimuth = z.atan2(x).to_degrees();
        *elevation = y.clamp(-1.0, 1.0).asin().to_degrees();
        return true;
    }
    false
}

fn shade_section(ui: &mut Ui, scene: &mut Scene) {
    let r = &mut scene.render;
    let mut on = r.shading.is_some();
    let can_shade = r.mode == Mode::Dvr && !r.preintegrated;
    if ui
        .add_enabled(can_shade, egui::Checkbox::new(&mut on, "shade"))
        .on_hover_text(
            "Phong-light every visible sample with its gradient normal (SPEC 4b); the gradient \
             h and filter are the isosurface section's unless set here",
        )
        .on_disabled_hover_text("Shading needs DVR mode without pre-integration")
        .changed()
    {
        r.shading = on.then(Shading::default);
    }
    let Some(sh) = r.shading.as_mut() else {
        return;
    };
    slider(
        ui,
        &mut sh.ambient,
        0.0..=1.0,
        "ka",
        "Ambient coefficient",
        false,
    );
    slider(
        ui,
        &mut sh.diffuse,
        0.0..=1.0,
        "kd",
        "Diffuse coefficient",
        false,
    );
    slider(
        ui,
        &mut sh.specular,
        0.0..=1.0,
        "ks",
        "Specular coefficient",
        false,
    );
    slider(
        ui,
        &mut sh.shininess,
        1.0..=256.0,
        "shininess",
        "Specular exponent",
        true,
    );
    let mut precomputed = sh.gradients == GradientSource::Precomputed;
    if ui
        .checkbox(&mut precomputed, "precomputed gradients")
        .on_hover_text(
            "One read of a gradient volume built once on the GPU (8 bytes a voxel, offset one \
             voxel) instead of six reads per sample: about twice as fast on lavapipe",
        )
        .changed()
    {
        sh.gradients = if precomputed {
            GradientSource::Precomputed
        } else {
            GradientSource::OnTheFly
        };
    }
    ui.checkbox(&mut scene.light.headlight, "headlight")
        .on_hover_text("The light at the eye (L = V), as VTK's default light");
    let mut ramp = sh.gradient_opacity.is_some();
    if ui
        .checkbox(&mut ramp, "gradient opacity")
        .on_hover_text(
            "Scale opacity by a ramp on the gradient magnitude |g| (density per unit of the \
             volume's frame): boundaries stand out of homogeneous tissue",
        )
        .changed()
    {
        sh.gradient_opacity = ramp.then_some([0.5, 4.0]);
    }
    if let Some([lo, hi]) = sh.gradient_opacity.as_mut() {
        slider(
            ui,
            lo,
            0.0..=50.0,
            "|g| from",
            "Opacity 0 at and below this",
            true,
        );
        slider(
            ui,
            hi,
            0.01..=100.0,
            "|g| to",
            "Full opacity from this on",
            true,
        );
        if *hi <= *lo {
            *hi = *lo * 1.5 + 0.01;
        }
    }
}

fn iso_section(ui: &mut Ui, scene: &mut Scene, panel: &mut Panel) {
    let iso = &mut scene.iso;
    slider(
        ui,
        &mut iso.gradient_h,
        0.0005..=0.1,
        "gradient h",
        "Central-difference offset in the volume's frame (below a texel gets blocky)",
        true,
    );
    egui::ComboBox::from_label("gradient filter")
        .selected_text(match iso.gradient_filter {
            GradientFilter::Hardware => "hardware",
            GradientFilter::Exact => "exact",
        })
        .show_ui(ui, |ui| {
            ui.selectable_value(
                &mut iso.gradient_filter,
                GradientFilter::Hardware,
                "hardware",
            );
            ui.selectable_value(&mut iso.gradient_filter, GradientFilter::Exact, "exact");
        })
        .response
        .on_hover_text("Trilinear weights of the texture unit (fixed point) or exact f32 ones");
    ui.add(egui::Slider::new(&mut iso.refine_steps, 0..=16).text("refine steps"))
        .on_hover_text("Bisection halvings that place the hit between two samples");
    slider(
        ui,
        &mut iso.min_alpha,
        0.0..=1.0,
        "min alpha",
        "With the transfer function, hits whose opacity is below this are skipped",
        false,
    );
    ui.checkbox(&mut iso.show_normals, "show normals")
        .on_hover_text("Colour = normal * 0.5 + 0.5");
    let m = &mut iso.material;
    rgb_edit(ui, &mut m.ambient, "ka", "Material ambient coefficient");
    rgb_edit(ui, &mut m.diffuse, "kd", "Material diffuse coefficient");
    rgb_edit(ui, &mut m.specular, "ks", "Material specular coefficient");
    slider(
        ui,
        &mut m.shininess,
        1.0..=1024.0,
        "shininess",
        "Specular exponent",
        true,
    );
    let l = &mut scene.light;
    ui.checkbox(&mut panel.light_follows_camera, "light follows camera")
        .on_hover_text("Keep the light at the eye");
    ui.add_enabled_ui(!panel.light_follows_camera, |ui| {
        ui.horizontal(|ui| {
            for (i, axis) in ["x", "y", "z"].iter().enumerate() {
                ui.add(
                    egui::DragValue::new(&mut l.position[i])
                        .speed(0.05)
                        .range(-20.0..=20.0)
                        .prefix(format!("{axis} ")),
                )
                .on_hover_text("Light position (world)");
            }
            ui.label("light");
        });
    });
    rgb_edit(ui, &mut l.ambient, "light ambient", "La");
    rgb_edit(ui, &mut l.diffuse, "light diffuse", "Ld");
    rgb_edit(ui, &mut l.specular, "light specular", "Ls");
}

fn camera_section(ui: &mut Ui, scene: &mut Scene, _panel: &mut Panel, actions: &mut Vec<Action>) {
    ui.collapsing("Camera", |ui| {
        ui.label("left drag: orbit, right/middle drag: pan, wheel: zoom, R: reset");
        slider(
            ui,
            &mut scene.camera.fov_y_deg,
            10.0..=120.0,
            "fov y",
            "Vertical field of view, degrees",
            false,
        );
        if ui
            .button("reset camera (R)")
            .on_hover_text("Back to the scene's camera")
            .clicked()
        {
            actions.push(Action::ResetCamera);
        }
        let c = &scene.camera;
        ui.label(format!(
            "eye ({:.2}, {:.2}, {:.2})  target ({:.2}, {:.2}, {:.2})",
            c.eye[0], c.eye[1], c.eye[2], c.target[0], c.target[1], c.target[2]
        ));
    });
}

fn files_section(ui: &mut Ui, panel: &mut Panel, actions: &mut Vec<Action>) {
    ui.collapsing("Files", |ui| {
        ui.label("Drop a volume or scene file on the window to open it.");
        ui.horizontal(|ui| {
            ui.text_edit_singleline(&mut panel.save_path)
                .on_hover_text("Scene JSON to write");
            if ui
                .button("save scene")
                .on_hover_text("`vkvol render` of this file gives the image shown")
                .clicked()
            {
                actions.push(Action::SaveScene(PathBuf::from(&panel.save_path)));
            }
        });
        ui.horizontal(|ui| {
            ui.text_edit_singleline(&mut panel.screenshot_path)
                .on_hover_text("PNG to write");
            if ui
                .button("screenshot")
                .on_hover_text("The rendered image without the overlay (as `vkvol render`)")
                .clicked()
            {
                actions.push(Action::Screenshot(PathBuf::from(&panel.screenshot_path)));
            }
        });
    });
}
