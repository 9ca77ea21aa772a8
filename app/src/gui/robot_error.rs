//! A robot that cannot be driven, as a blocking dialog: the file and the problem, and the
//! built-in robot offered explicitly. Nothing is recorded meanwhile: a `--record` launch with a
//! broken URDF starts recording only once the operator has chosen the built-in robot.

/// What the operator answered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotErrorAnswer {
    /// Drive the built-in robot (already driving), and start what the launch asked for.
    UseBuiltin,
    /// Keep driving the robot that drove before the failed switch.
    KeepCurrent,
    /// Close the window.
    Quit,
}

/// The dialog's state: up while `Some`.
pub struct RobotErrorDialog {
    message: String,
    /// At launch (the built-in robot stands in) rather than a switch from the bar.
    at_launch: bool,
}

impl RobotErrorDialog {
    /// The dialog for a robot given at launch that failed to load.
    pub fn at_launch(message: String) -> Self {
        Self {
            message,
            at_launch: true,
        }
    }

    /// The dialog for a robot chosen in the bar that failed to load.
    pub fn on_switch(message: String) -> Self {
        Self {
            message,
            at_launch: false,
        }
    }

    /// Shows the dialog; the operator's answer once given.
    pub fn show(
        &self,
        ctx: &egui::Context,
        builtin: &str,
        current: &str,
    ) -> Option<RobotErrorAnswer> {
        let mut answer = None;
        super::modal("robot error").show(ctx, |ui| {
            ui.set_max_width(560.0);
            ui.heading("This robot cannot be driven");
            ui.colored_label(ui.visuals().error_fg_color, &self.message);
            ui.label(
                "Nothing has been recorded with it. Fix the file (or write a profile beside \
                 it: `tandem robot inspect URDF --write`) and open it again from the bar.",
            );
            ui.separator();
            ui.horizontal(|ui| {
                if self.at_launch {
                    if ui
                        .button(format!("Drive the built-in {builtin}"))
                        .on_hover_text("the recording asked for at launch starts with it")
                        .clicked()
                    {
                        answer = Some(RobotErrorAnswer::UseBuiltin);
                    }
                    if ui.button("Quit").clicked() {
                        answer = Some(RobotErrorAnswer::Quit);
                    }
                } else if ui.button(format!("Keep driving {current}")).clicked() {
                    answer = Some(RobotErrorAnswer::KeepCurrent);
                }
            });
        });
        answer
    }
}
