#version 330
// A full-screen triangle at the far plane; its rays give the sky's colour.
uniform mat4 u_inv_viewproj;
out vec3 v_ray;
void main() {
    vec2 p = vec2((gl_VertexID == 1) ? 3.0 : -1.0, (gl_VertexID == 2) ? 3.0 : -1.0);
    vec4 far = u_inv_viewproj * vec4(p, 1.0, 1.0);
    vec4 near = u_inv_viewproj * vec4(p, -1.0, 1.0);
    v_ray = far.xyz / far.w - near.xyz / near.w;
    gl_Position = vec4(p, 1.0, 1.0);
}
