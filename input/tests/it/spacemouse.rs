//! SpaceMouse HID reports of both layouts, device matching and resting-noise calibration.

use std::time::Instant;

use tandem_input::spacemouse::{
    Report, RestCalibration, SpaceMouse, SpaceMouseReader, VENDOR_3DCONNEXION, VENDOR_LOGITECH,
    is_spacemouse, parse_report,
};

#[test]
fn split_and_combined_reports_parse() {
    // Captured from a SpaceNavigator (split reports): push right, then twist.
    let translation = [0x01, 0x5e, 0x01, 0xf6, 0xff, 0x00, 0x00];
    let rotation = [0x02, 0x00, 0x00, 0x03, 0x00, 0xa2, 0xfe];
    assert_eq!(
        parse_report(&translation),
        Some(Report::Translation([350, -10, 0]))
    );
    assert_eq!(
        parse_report(&rotation),
        Some(Report::Rotation([0, 3, -350]))
    );
    // A SpaceMouse Compact (combined report): translation then rotation.
    let combined = [
        0x01, 0x10, 0x00, 0xe0, 0xff, 0x2c, 0x01, 0x05, 0x00, 0xfb, 0xff, 0x00, 0x00,
    ];
    assert_eq!(
        parse_report(&combined),
        Some(Report::Combined([16, -32, 300, 5, -5, 0]))
    );
    assert_eq!(
        parse_report(&[0x03, 0x02, 0x00]),
        Some(Report::Buttons(0b10))
    );
    assert_eq!(
        parse_report(&[0x01, 0x00]),
        None,
        "a short report is skipped"
    );
    assert_eq!(
        parse_report(&[0x17, 1, 2, 3]),
        None,
        "a vendor report is skipped"
    );
    assert_eq!(parse_report(&[]), None);
}

#[test]
fn reports_build_a_normalised_state() {
    let mut mouse = SpaceMouse::default();
    mouse.apply(Report::Translation([350, -175, 0]));
    mouse.apply(Report::Rotation([0, 0, 700]));
    mouse.apply(Report::Buttons(0b01));
    let state = mouse.state(2);
    assert_eq!(state.axes["tx"], 1.0);
    assert_eq!(state.axes["ty"], -0.5);
    assert_eq!(state.axes["rz"], 1.0, "clamped");
    assert!(state.buttons["button0"] && !state.buttons["button1"]);
}

#[test]
fn devices_are_matched_by_vendor_and_usage_not_product() {
    assert!(is_spacemouse(VENDOR_3DCONNEXION, 0x01, 0x08));
    assert!(is_spacemouse(VENDOR_LOGITECH, 0x01, 0x08));
    assert!(
        !is_spacemouse(VENDOR_LOGITECH, 0x01, 0x02),
        "a Logitech mouse is not one"
    );
    assert!(!is_spacemouse(0x1234, 0x01, 0x08));
}

#[test]
fn resting_noise_is_calibrated_away() {
    let mut calibration = RestCalibration::default();
    for i in 0..RestCalibration::SAMPLES {
        let jitter = (i % 5) as i16 - 2;
        calibration.add(&[jitter, -jitter, 4, 0, 1, -3]);
        if i + 1 < RestCalibration::SAMPLES {
            assert!(calibration.deadzone().is_none());
        }
    }
    let deadzone = calibration.deadzone().expect("calibrated");
    assert_eq!(deadzone, [3, 3, 6, 2, 2, 5]);
    let mut mouse = SpaceMouse {
        rest_deadzone: deadzone,
        ..SpaceMouse::default()
    };
    mouse.apply(Report::Combined([2, -3, 5, 1, 2, -4]));
    assert!(
        mouse.state(0).axes.values().all(|&v| v == 0.0),
        "resting noise reads zero"
    );
    mouse.apply(Report::Combined([100, 0, 0, 0, 0, 0]));
    assert!(mouse.state(0).axes["tx"] > 0.28);
}

/// A combined report with these raw axes.
fn combined(raw: [i16; 6]) -> Vec<u8> {
    let mut bytes = vec![0x01];
    for v in raw {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes
}

#[test]
fn the_reader_measures_resting_noise_then_scales_and_remeasures_it_on_request() {
    let mut reader = SpaceMouseReader::default();
    assert!(reader.on_report(&combined([100, 0, 0, 0, 0, 0])));
    assert_eq!(
        reader.state().axes["tx"],
        0.0,
        "nothing drives while measuring"
    );
    reader.recalibrate();
    // Hands off: noise of up to 4 units on tx.
    for i in 0..RestCalibration::SAMPLES {
        let noise = [(i % 9) as i16 - 4, 1, -2, 0, 1, 0];
        assert!(reader.on_report(&combined(noise)));
    }
    let deadzone = reader
        .measured_deadzone()
        .expect("calibrated after the samples");
    assert_eq!(deadzone[0], 6, "1.5 × the largest resting value");
    // Resting noise now reads zero; a real push does not.
    assert!(reader.on_report(&combined([5, 0, 0, 0, 0, 0])));
    assert_eq!(reader.state().axes["tx"], 0.0);
    assert!(reader.on_report(&combined([175, 0, 0, 0, 0, 0])));
    assert!((reader.state().axes["tx"] - 0.5).abs() < 1e-6);
    // The operator widens the deadzone: the same 5-unit drift stays zero, 10 units too.
    reader.set_scale(2.0);
    assert!(reader.on_report(&combined([10, 0, 0, 0, 0, 0])));
    assert_eq!(reader.state().axes["tx"], 0.0);
    // Recalibrating forgets the measurement until enough new samples came in.
    reader.recalibrate();
    assert_eq!(reader.measured_deadzone(), None);
    assert!(reader.on_report(&combined([175, 0, 0, 0, 0, 0])));
    assert_eq!(
        reader.state().axes["tx"],
        0.0,
        "nothing drives while measuring"
    );
    // A button press shows, and reports that are not a SpaceMouse's are refused.
    assert!(reader.on_report(&[0x03, 0x01, 0x00]));
    assert!(reader.state().buttons["button0"]);
    assert!(!reader.on_report(&[0x17, 1, 2]));
}

#[test]
fn a_puck_silent_at_rest_is_calibrated_when_the_window_ends_and_a_push_meanwhile_is_capped() {
    // No report at all while hands are off: the window ends with the narrowest deadzone.
    let mut silent = SpaceMouseReader::default();
    let connected = Instant::now();
    silent.end_calibration_if_due(connected);
    assert_eq!(silent.measured_deadzone(), None, "still measuring");
    silent.end_calibration_if_due(connected + RestCalibration::WINDOW);
    assert_eq!(silent.measured_deadzone(), Some([2; 6]));
    assert!(silent.on_report(&combined([35, 0, 0, 0, 0, 0])));
    assert!(
        (silent.state().axes["tx"] - 0.1).abs() < 1e-6,
        "a light push drives"
    );

    // The operator pushes hard during the measurement: the deadzone stays at a tenth of full
    // scale, so the puck still drives afterwards.
    let mut pushed = SpaceMouseReader::default();
    for _ in 0..RestCalibration::SAMPLES {
        assert!(pushed.on_report(&combined([350, -350, 0, 0, 0, 0])));
    }
    let deadzone = pushed.measured_deadzone().expect("calibrated");
    assert_eq!(deadzone[0], RestCalibration::MAX_DEADZONE);
    assert!(pushed.on_report(&combined([175, 0, 0, 0, 0, 0])));
    assert!((pushed.state().axes["tx"] - 0.5).abs() < 1e-6);
    // Ending a finished measurement changes nothing.
    pushed.end_calibration_if_due(Instant::now() + 2 * RestCalibration::WINDOW);
    assert_eq!(pushed.measured_deadzone(), Some(deadzone));
}
