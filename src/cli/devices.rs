//! `saccade devices`: the serial ports a mirror controller may be on, and
//! the GenICam cameras Aravis sees (with the `aravis` feature).

use crate::error::Result;

pub fn devices_command() -> Result<()> {
    let ports = serialport::available_ports().unwrap_or_default();
    println!("serial ports (for --mirror serial:PATH):");
    if ports.is_empty() {
        println!("  none found");
    }
    for p in ports {
        let kind = match p.port_type {
            serialport::SerialPortType::UsbPort(u) => format!(
                "USB {:04x}:{:04x}{}",
                u.vid,
                u.pid,
                u.product.map(|s| format!(" {s}")).unwrap_or_default()
            ),
            serialport::SerialPortType::PciPort => "PCI".into(),
            serialport::SerialPortType::BluetoothPort => "Bluetooth".into(),
            serialport::SerialPortType::Unknown => "unknown".into(),
        };
        println!("  {}  ({kind})", p.port_name);
    }
    println!("an emulated controller: `saccade emulate mirror --pty` prints its port");
    list_cameras();
    Ok(())
}

#[cfg(feature = "aravis")]
fn list_cameras() {
    let cams = crate::devices::genicam::list_cameras();
    println!("GenICam cameras (for --search-camera/--wide-camera ID):");
    if cams.is_empty() {
        println!("  none found (GigE Vision cameras must be on this machine's subnet)");
    }
    for [id, vendor, model, protocol, address] in cams {
        println!("  {id}  {vendor} {model}, {protocol} at {address}");
    }
}

#[cfg(not(feature = "aravis"))]
fn list_cameras() {
    println!(
        "GenICam cameras: not in this build; build with `--features aravis` (needs libaravis-dev)"
    );
}
